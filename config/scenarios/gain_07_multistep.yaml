# Seed Section 5.2.2, Fig 13: position-sensor gain 0.7 (30 % degradation) from t = 12 s on multi-steps,
# with and without FTC. Steps of 0.05 m held 2 s (retraction of 0.05 m takes >= 0.55 s at the relief limit),
# up-down-down-up every 8 s so the windows before and after the fault hold the same mix of fast extension
# and slow (relief-limited) retraction steps, and RMSE before/after compares like with like.
scenario:
  description: "Fig 13: sensor gain 0.7 from 12 s on multi-steps"
  duration: 30.0
  seed: 3
  variants:
    ftc_on: {ftc_switch: {enabled: true}}
    ftc_off: {ftc_switch: {enabled: false}}
    # The seed's geometry (docs/experiments.md): the sensor's zero at the start of the motion (0.25 m), so the
    # 30 % gain loss is 0.3 (x - 0.25), at most 15 mm on these +-0.05 m steps, instead of 0.3 x ~ 75 mm.
    ftc_off_seed_zero: {ftc_switch: {enabled: false}, plant_sim: {sensors: {position_zero: 0.25}}}
plant_sim:
  ros__parameters:
    faults:
      names: [degraded]
      degraded: {kind: gain, sensor: position, start: 12.0, end: .inf, value: 0.7}
controller:
  ros__parameters:
    reference:
      type: multistep
      multistep: {levels: [0.25, 0.30, 0.25, 0.20], hold_time: 2.0}
