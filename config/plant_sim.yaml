# Parameters of the plant simulator node (eha_plant_sim/plant_sim) and of the plant core.
# SI units. Sources: seed Table 1 / Table 2 / assumption; each is explained in docs/model.md.
plant_sim:
  ros__parameters:
    model:
      area_head: 1.26e-3            # m^2      Table 1
      area_rod: 8.8e-4              # m^2      Table 1
      valve_area: 2.54e-6           # m^2      Table 1 (printed "mm^2"; the value is m^2)
      pump_displacement: 16.3e-6    # m^3/rev  Table 1 (16.3 cm^3/rev)
      motor_gain: 300.0             # rpm/V    Table 2 (k_s)
      command_limit: 10.0           # V        servo drive input range (assumption)
      load_force: 196.133           # N        Table 1 (20 kgf, opposing extension)
      piston_mass: 0.43             # kg       Table 1
      bulk_modulus_max: 1.5e9       # Pa       Table 1
      bulk_modulus_a: 0.4           # 1        eq 3 (sign corrected)
      bulk_modulus_b: 2.0e-7        # 1/Pa     eq 3 (printed 2e7; sign and exponent corrected)
      fluid_density: 870.0          # kg/m^3   Table 1
      relief_pressure: 4.0e6        # Pa       Table 1 (40 bar)
      relief_override: 2.0e5        # Pa       assumption: full pump flow at 42 bar
      stroke: 0.5                   # m        Table 1 (500 mm)
      volume_pump_line: 1.996e-4    # m^3      Table 2 (0.1996 L)
      volume_head: 3.94e-5          # m^3      Table 2 (0.0394 L)
      volume_rod: 2.01e-4           # m^3      Table 2 (0.201 L)
      viscous_up: 5915.8            # N s/m    Table 2
      viscous_down: 22554.0         # N s/m    Table 2
      coulomb_up: 28.62             # N        Table 2
      coulomb_down: 364.02          # N        Table 2
      stiction_up: 774.12           # N        Table 2
      stiction_down: 774.12         # N        missing in Table 2: assumed equal to F_su
      stribeck_velocity_up: 1.2e-4  # m/s      Table 2
      stribeck_velocity_down: 7.541e-3  # m/s  Table 2
      friction_velocity_eps: 1.0e-4 # m/s      assumption: tanh(v/eps) for sign(v)
      valve_transition_dp: 5.0e3    # Pa       assumption: laminar transition of the orifice law
      cv_dp_min: 3.0e5              # Pa       eq 6 fit domain, lower end (Cv = 0.128 there)
      cv_dp_max: 4.644e6            # Pa       eq 6 fit domain, upper end (local maximum, Cv = 3.70)
      cv_coefficients: [-1.100e-2, 2.040e-1, -1.5263, 5.8795, -12.17865832, 12.146, -2.204, -1.890e-2]
      stop_stiffness: 1.0e7         # N/m      assumption
      stop_damping: 2.0e4           # N s/m    assumption
      pressure_floor: 0.0           # Pa       assumption: gauge pressure cannot fall below 0 (cavitation)
    # --- plant simulator node and core (docs/plant_sim.md) ---
    sample_period: 0.001            # s        seed Section 5.1.3 (1 ms); read-only
    clock_mode: lockstep            # lockstep (plant owns /clock, waits for each command) | realtime
    start_mode: immediate           #          immediate | on_request (wait for ~/start, std_srvs/Trigger); read-only
    stop_time: 0.0                  # s        last sample of a run (0 = run until shut down); read-only
    republish_timeout: 0.1          # s (wall) lockstep: re-publish sample k when its command is this late
    watchdog:                       # read-only (docs/safety.md)
      command_timeout: 0.05         # s (wall) realtime: no valid command this long -> 0 V + valves closed (hold)
      lockstep_stall_timeout: 2.0   # s (wall) lockstep: waiting this long for one command -> diagnostics ERROR
    seed: 1                         # sensor-noise and noise-burst generators; read-only
    diagnostics_period: 0.1         # s (wall) /diagnostics period; read-only
    integrator:
      substeps: 2                   # SDIRK2 sub-steps per sample period; read-only
    initial:
      position: 0.25                # m        piston at rest, pressures in static equilibrium (computed)
    command:
      out_of_range: clamp           # |V| > model.command_limit: clamp | reject (hold last valid)
    sensors:                        # noise std from the seed's R_k (Section 5.1.2), converted to SI
      position_std: 0.015           # m        R_k row 2: .015^2 m^2
      position_zero: 0.0            # m        the position sensor measures from here (full retraction); read-only
      p1_std: 2.0e5                 # Pa       R_k row 3: 2^2 bar^2
      p_head_std: 2.0e5             # Pa       R_k row 4: 2^2 bar^2
      p_rod_std: 2.0e5              # Pa       R_k row 5: printed "2", read as 2^2 bar^2
    faults:
      names: []                     # no sensor fault by default; config/faults/*.yaml hold the seed's cases
    sources:                        #          expected publisher (ROS node name) of /eha/command; others are dropped (docs/security.md)
      controller: controller
    stamps:
      tolerance: 1.0                # s        stamp discipline: max lead over the expected next stamp (realtime also lag)
