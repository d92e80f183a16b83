# Parameters of the controller node (eha_belbic/controller): BELBIC (seed Section 4.3 / 5.1.1, eqs 39-47),
# the PID baseline and the reference generator. docs/controller.md explains every value; SI units except
# inside BELBIC, whose gains are the seed's in millimetres and millivolts (belbic.length_unit / command_unit).
controller:
  ros__parameters:
    controller_type: belbic         #          belbic | pid (read-only)
    sample_period: 0.001            # s        the plant's sample period (read-only)
    output_limit: 10.0              # V        motor command range, = plant model.command_limit
    feedback:
      topic: /eha/ftc/feedback      #          FTC switch output; /eha/sensors/position for stand-alone use
      qos: reliable                 #          reliable | best_effort (use best_effort for the raw sensor topic)
    publish_signals: true           #          internal signals on /eha/controller/signals
    diagnostics_period: 0.1         # s        /diagnostics at 10 Hz
    clock_mode: lockstep            #          lockstep | realtime (read-only; eha run sets it with --mode)
    feedback_timeout: 0.02          # s        no usable feedback this long -> 0 V (read-only; docs/safety.md)
    conditioning:                   # shared by BELBIC and PID
      feedback_time_constant: 0.03  # s        thalamus noise reduction: first-order low-pass of the feedback
      derivative_time_constant: 0.02 # s       low-pass before the derivative of the error
      error_integral_limit: 2.5     # m s      |int e| bound: K_i * 2.5 = 10 V, the full output range
    belbic:
      sensory_gains: [180.0, 3.0, 20.0]   # eq 46: S = [180 e, 3 int u dt, 20 y_r]   (mm, mV)
      reward_gains: [100.0, 4.0, 0.2]     # eq 47: Rew = 100 e + 4 int e + 0.2 de/dt (mm -> mV, = V/m in SI)
      alpha: 3.0e-7                 #          eq 42 amygdala learning rate (seed 5.1.1)
      beta: 2.0e-6                  #          eq 43 orbitofrontal learning rate (seed 5.1.1)
      length_unit: 0.001            # m        the seed's gains are in millimetres ...
      command_unit: 0.001           # V        ... and millivolts (docs/controller.md "Units")
      amygdala_weight_max: 0.5      #          V_i in [0, 0.5] (Moren's weight bound; unbounded eq 42 diverges)
      orbitofrontal_weight_limit: 0.5 #        W_i in [-0.5, 0.5]
      initial_amygdala_weights: [0.0, 0.0, 0.0, 0.0]   # [V_e, V_u, V_r, V_th]: learning from scratch
      initial_orbitofrontal_weights: [0.0, 0.0, 0.0]   # [W_e, W_u, W_r]
      ofc_sees_thalamus: true       #          OFC inhibits A_th too (false = eq 43 as printed; see docs)
      learning: true                #          false freezes the weights
      command_integral_limit: 1.0   # V s      |int u| bound of the sensory input S_2 (anti-windup; see docs)
      reward_zero_band: 0.0         # V        eq 43 Rew = 0 branch when |Rew| <= band (0 = exactly zero)
    pid:                            # baseline: the seed's reward (eq 47) used directly as the control law
      kp: 100.0                     # V/m
      ki: 4.0                       # V/(m s)
      kd: 0.2                       # V s/m
    reference:
      source: internal              #          internal (generated) | topic (/eha/controller/reference)
      time_origin: auto             #          auto: stamp in lockstep (sim time), first_sample in realtime (t = 0 at the first feedback)
      type: sine                    #          sine | saw | multistep | hold
      hold:
        position: 0.25              # m
      sine:                         # seed Fig 11 shape (0.7 Hz x 0.4 m is infeasible): peak speed 0.050 m/s
        offset: 0.25                # m
        amplitude: 0.08             # m
        frequency: 0.1              # Hz
        phase: 0.0                  # rad
      saw:                          # seed Fig 12 shape: triangle 0.15 <-> 0.35 m, period 10 s, 0.040 m/s
        offset: 0.25                # m
        amplitude: 0.10             # m
        frequency: 0.1              # Hz
        phase: 0.0                  # rad      0 = mid level, rising (starts where the plant rests)
      multistep:                    # seed Fig 13 shape: 0.05 m stairs up and down, 4 s per level
        levels: [0.25, 0.30, 0.35, 0.30, 0.25, 0.20, 0.15, 0.20]   # m
        hold_time: 4.0              # s
        transition_time: 0.0        # s        0 = ideal steps
        repeat: true
      min_position: 0.02            # m        envelope: 20 mm clear of the end stops (stroke 0.5 m)
      max_position: 0.48            # m
      max_extension_speed: 0.30     # m/s      envelope: plant extends at <= 0.36 m/s (40 bar relief)
      max_retraction_speed: 0.08    # m/s      envelope: plant retracts at <= 0.092 m/s (relief at ~1 V)
    sources:                        #          expected publisher (ROS node name) of the feedback topic; others are dropped (docs/security.md)
      ftc_switch: ftc_switch        #          feedback.topic = /eha/ftc/feedback
      plant: plant_sim              #          feedback.topic = a sensor topic (a hardware driver: its node name)
    stamps:
      tolerance: 1.0                # s        stamp discipline: max lead over the expected next stamp (realtime also lag)
