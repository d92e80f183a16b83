# Parameters of the observer node (eha_observer/observer): EKBUIO state and sensor-fault estimator and the
# fault detector. SI units. docs/observer.md explains each value and the unit conversion of the seed's
# Q_c^a and R_k (Section 5.1.2: the seed writes pressures in bar).
observer:
  ros__parameters:
    plant_params_file: ""         #          "" = the plant's own config/plant_sim.yaml (model.* block)
    sample_period: 0.001          # s        1 kHz, as the plant (checked against the plant file)
    integrator:
      substeps: 2                 #          SDIRK2 sub-steps per sample, as the plant's default
    noise:
      q_velocity: 1.0e-10         # m^2/s^3  seed Q_c^a[1]
      q_position: 1.0e-12         # m^2/s    seed Q_c^a[2]
      q_pressure: 1.0             # Pa^2/s   seed Q_c^a[3..5] = 1e-10 bar^2/s
      q_fault: 2.25e-7            # m^2/s    seed Q_c^a[6] (random walk of d^s in the covariance)
      position_std: 0.015         # m        seed R_k: 0.015^2 m^2
      p1_std: 2.0e5               # Pa       seed R_k: 2^2 bar^2
      p_head_std: 2.0e5           # Pa       seed R_k: 2^2 bar^2
      p_rod_std: 2.0e5            # Pa       seed R_k: "2" read as 2^2 bar^2
      q_scale: 1.0                #          tuning multiplier of Q
      r_scale: 1.0                #          tuning multiplier of R (variances)
    fault:
      time_constant: 0.010        # s        d^s estimate time constant (0 = seed eq 29: raw residual)
    calibration_time: 2.0         # s        start-up: consistent position readings calibrate the position estimate
    calibration_gate: 4.0         # std      start-up: a reading beyond this (+ the piston's physical travel) is not used
    initial:
      velocity_std: 0.05          # m/s      piston assumed at rest at start-up
      position_source: prior      #          prior (known rest / home position) | sensor (first reading)
      position: 0.25              # m        the plant's initial.position (rest position of the rig)
      position_std: 0.0005        # m        homing repeatability (end stop / reference mark)
    validity:
      position_min: -0.25         # m        readings outside [min, max] are excluded and counted
      position_max: 0.75          # m
      pressure_min: -1.0e6        # Pa       -10 bar
      pressure_max: 1.0e7         # Pa       100 bar (relief at 40 bar)
    detector:
      kappa: 0.03                 # m        seed Section 5.1.3
      persistence: 1              # samples  1 = seed rule
      latch: false
      release_ratio: 1.0          #          1 = no hysteresis (seed)
      release_persistence: 1      # samples
    isolation:                    # docs/observer.md "Sensor-fault isolation" (bank of EKBUIOs, GOS)
      enabled: true               #          bank of three EKBUIOs, each blind to one pressure sensor
      mean_shift: 1.0             # sigma    CUSUM reference shift delta of the normalised residual
      mean_threshold: 20.0        #          CUSUM threshold h (log-likelihood ratio)
      residual_clip: 4.0          # sigma    residual clipped to +-4 sigma in the mean CUSUM (robust to a short mismatch)
      consistency_ratio: 0.5      #          blind member consistent: its other statistics below 0.5 of the thresholds
      variance_ratio: 0.25        #          variance of a frozen / attenuated output over the healthy one
      variance_threshold: 25.0    #          variance-collapse CUSUM threshold (log-likelihood ratio)
      dropout_samples: 20         # samples  no usable reading this long: the sensor is isolated
      pressure_process_noise: 3.0e+12  # Pa^2/s bank members' Q on P1, Ph, Pr (0.55 bar per 1 ms step): model uncertainty (docs/observer.md "Model mismatch")
    adaptation:                   # docs/observer.md "Model mismatch": online effective-parameter factors (Ljung 1979 RPEM)
      enabled: true               #          estimate them and feed the observer's and the bank's model (docs/observer.md "Model mismatch")
      bulk_modulus_std: 0.3       #          prior std of the effective bulk-modulus factor (0 = not estimated)
      friction_std: 0.3           #          prior std of the friction factor (viscous, Coulomb, stiction)
      load_std: 0.5               #          prior std of the external-load factor
      valve_area_std: 0.0         #          valve-area factor: not estimated (+-10 % is within the residual tests)
      random_walk: 3.0e-2         # 1/sqrt(s) drift of every factor: keeps P_theta from collapsing on one regime
      perturbation: 1.0e-3        #          factor step of the directional derivatives
      factor_min: 0.3             #          plausible range of a factor
      factor_max: 3.0
      innovation_scale: 1.0       #          innovation covariance multiplier in the factor update (coloured residuals)
      uncertainty_floor: 0.0      #          factor std the residual normalisation keeps after convergence (model-error floor)
      during_calibration: true    #          factors updated during the start-up calibration too (measured better on the sine)
      inflate_residuals: false    #          add H P_theta H^T to the bank's residual variance (measured: worse, see docs)
      min_speed: 0.005            # m/s      factors updated only in motion (at rest: stiction band, not identifiable)
      max_rate: 2.0               # 1/s      largest change of a factor per second (trust region of the linearised step)
      freeze_ratio: 0.5           #          no adaptation while a bank statistic is above 0.5 of its threshold
    health:                       # docs/safety.md
      max_covariance_trace: 100.0 #          normalised trace of P above this (or non-finite): reset from the measurements
      input_timeout: 0.5          # s (wall) an input without messages this long is reported silent
    clock_mode: lockstep          #          lockstep (sim time, wait for the command of k-1) | realtime
    sample_repeat_grace: 0.02     # s (wall) after a re-published part before the sample's missing parts count as dropouts
    sample_timeout: 0.3           # s (wall) an incomplete sample waits this long, then missing parts = dropout (> the plant's republish_timeout, so a part lost in transport is re-sent first)
    lockstep_command_timeout: 5.0 # s (wall) lockstep: a sample waits this long for the command of k-1 (it exists: the plant stepped on it), then the latest earlier one is used
    diagnostics_period: 0.1       # s        /diagnostics at 10 Hz
    diagnostics:
      nis_window: 1000            # samples  moving NIS average on /diagnostics
    sources:                      #          expected publisher (ROS node name) of each ring input; others are dropped (docs/security.md)
      plant: plant_sim            #          sensors (a hardware driver: its node name)
      controller: controller      #          command
    stamps:
      tolerance: 1.0              # s        stamp discipline: max lead over the expected next stamp (realtime also lag)
