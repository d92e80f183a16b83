# Fault catalogue (docs/faults.md, `eha faults`): one variant per fault kind of the plant's injector
# (docs/plant_sim.md "Sensor faults") on the position sensor, and gain 0.5, step +5 bar, stuck, drift and dropout
# on each pressure sensor (isolated by the observer's bank, docs/observer.md), FTC on, on the sine of additive_sine
# (0.25 + 0.08 sin(2 pi 0.1 t) m, peak 0.05 m/s). The fault starts at 10 s, after the observer's 2 s
# calibration and BELBIC's learning transient; `eha faults --onset T` moves every fault window to T.
# Magnitudes: well above the detector's kappa = 0.03 m (seed Section 5.1.3) where the kind has one, so
# each row shows detection and the loop on the estimate; `none` is the fault-free reference (false alarms).
scenario:
  description: "Fault catalogue: every fault kind on the position sensor, five kinds on each pressure sensor, FTC on"
  duration: 20.0
  seed: 11
  variants:
    none: {}
    step: {plant_sim: {faults: {names: [f], f: {kind: step, start: 10.0, value: 0.1}}}}
    drift: {plant_sim: {faults: {names: [f], f: {kind: ramp, start: 10.0, rate: 0.05}}}}
    sinusoid: {plant_sim: {faults: {names: [f], f: {kind: sine, start: 10.0, amplitude: 0.06, frequency: 2.0}}}}
    gain_0: {plant_sim: {faults: {names: [f], f: {kind: gain, start: 10.0, value: 0.0}}}}
    gain_0.7: {plant_sim: {faults: {names: [f], f: {kind: gain, start: 10.0, value: 0.7}}}}
    stuck: {plant_sim: {faults: {names: [f], f: {kind: stuck, start: 10.0}}}}
    dropout: {plant_sim: {faults: {names: [f], f: {kind: dropout, start: 10.0, end: 10.2}}}}
    noise_burst: {plant_sim: {faults: {names: [f], f: {kind: noise, start: 10.0, end: 11.0, std: 0.1}}}}
    nonfinite_burst: {plant_sim: {faults: {names: [f], f: {kind: nonfinite, start: 10.0, end: 10.1, replacement: nan}}}}
    p1_gain_0.5: {plant_sim: {faults: {names: [f], f: {kind: gain, sensor: p1, start: 10.0, value: 0.5}}}}
    p1_step: {plant_sim: {faults: {names: [f], f: {kind: step, sensor: p1, start: 10.0, value: 5.0e+5}}}}
    p1_stuck: {plant_sim: {faults: {names: [f], f: {kind: stuck, sensor: p1, start: 10.0}}}}
    p1_drift: {plant_sim: {faults: {names: [f], f: {kind: ramp, sensor: p1, start: 10.0, rate: 2.0e+6}}}}
    p1_dropout: {plant_sim: {faults: {names: [f], f: {kind: dropout, sensor: p1, start: 10.0, end: 10.2}}}}
    p_head_gain_0.5: {plant_sim: {faults: {names: [f], f: {kind: gain, sensor: p_head, start: 10.0, value: 0.5}}}}
    p_head_step: {plant_sim: {faults: {names: [f], f: {kind: step, sensor: p_head, start: 10.0, value: 5.0e+5}}}}
    p_head_stuck: {plant_sim: {faults: {names: [f], f: {kind: stuck, sensor: p_head, start: 10.0}}}}
    p_head_drift: {plant_sim: {faults: {names: [f], f: {kind: ramp, sensor: p_head, start: 10.0, rate: 2.0e+6}}}}
    p_head_dropout: {plant_sim: {faults: {names: [f], f: {kind: dropout, sensor: p_head, start: 10.0, end: 10.2}}}}
    p_rod_gain_0.5: {plant_sim: {faults: {names: [f], f: {kind: gain, sensor: p_rod, start: 10.0, value: 0.5}}}}
    p_rod_step: {plant_sim: {faults: {names: [f], f: {kind: step, sensor: p_rod, start: 10.0, value: 5.0e+5}}}}
    p_rod_stuck: {plant_sim: {faults: {names: [f], f: {kind: stuck, sensor: p_rod, start: 10.0}}}}
    p_rod_drift: {plant_sim: {faults: {names: [f], f: {kind: ramp, sensor: p_rod, start: 10.0, rate: 2.0e+6}}}}
    p_rod_dropout: {plant_sim: {faults: {names: [f], f: {kind: dropout, sensor: p_rod, start: 10.0, end: 10.2}}}}
    p_head_gain_then_position_step:
      plant_sim:
        faults:
          names: [ph, pos]
          ph: {kind: gain, sensor: p_head, start: 10.0, value: 0.5}
          pos: {kind: step, sensor: position, start: 12.0, value: 0.1}
ftc_switch:
  ros__parameters:
    enabled: true
controller:
  ros__parameters:
    reference: {type: sine}
