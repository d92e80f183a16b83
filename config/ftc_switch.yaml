# Parameters of the FTC flag switch node (eha_ftc_switch/ftc_switch). docs/ftc_switch.md explains each rule.
ftc_switch:
  ros__parameters:
    enabled: true                 # false = always the sensor (the seed's "without FTC" comparison runs)
    clock_mode: lockstep          # lockstep (sim-time stamps; wait for sensor, estimate and fault message of one stamp) | realtime (as on every node; formerly `sync`)
    return_policy: latch          # latch: stay on the estimate once the flag was set (seed, safest) | return
    return_after_samples: 500     # samples  return policy: 0.5 s of clean samples at 1 kHz before the sensor is trusted again
    return_max_deviation: 0.03    # m        clean = flag 0 and |sensor - estimate| <= this (kappa of Section 5.1.3)
    max_missing_sensor_samples: 3 # samples  missing sensor messages bridged with the estimate (lost packet) before it counts as a fault
    max_hold_samples: 10          # samples  hold the last feedback over short gaps (10 ms), then forward nothing
    max_estimate_age: 0.005       # s        observer outputs older than this are stale
    extrapolate_estimate: true    #          older estimate advanced to t_k with its velocity
    realtime_wait: 0.002          # s        realtime: wall time a sample waits for the observer
    sensor_grace: 0.3             # s        a sample whose estimate and fault message are in waits this long for its sensor (dropout); > the plant's republish_timeout, so a message lost in transport is re-sent first
    lockstep_timeout: 5.0         # s        lockstep: wall time before a missing observer output counts as lost (0 = forever)
    diagnostics_period: 0.1       # s        /diagnostics at 10 Hz
    sensor_min: -0.5              # m        plausible sensor range: one stroke (0.5 m) beyond either end;
    sensor_max: 1.0               # m        outside = fault evidence like a non-finite reading (rule 2)
    allow_runtime_disable: false  #          read-only; true (bench work only) lets a runtime set switch `enabled` off
    input_timeout: 0.5            # s        an input without messages this long is reported silent
    sample_period: 0.001          # s        the plant's sample period (lockstep stamps are multiples of it; read-only)
    sources:                      #          expected publisher (ROS node name) of each ring input; others are dropped (docs/security.md)
      plant: plant_sim            #          position sensor (a hardware driver: its node name)
      observer: observer          #          estimate, sensor fault
    stamps:
      tolerance: 1.0              # s        stamp discipline: max lead over the expected next stamp (realtime also lag)
