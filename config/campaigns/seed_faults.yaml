# The seed's three position-sensor faults (Nahian et al. 2016, Section 5.2: additive bias on the sine, Fig 11;
# dead sensor (gain ~0) on the saw, Fig 12; degraded gain on the multi-steps, Fig 13), each at three sizes,
# x 10 noise seeds x the plant's bulk modulus and friction off by +-20 % (one at a time; the observer keeps
# the nominal model) x FTC on / off, with a kappa x persistence sweep of the detector on every run's d^s.
# 3 x 3 x 10 x 5 x 2 = 900 runs of 15 s, every fault from 9 s (the seed's Fig 12 onset).
# Run: eha campaign config/campaigns/seed_faults.yaml (docs/campaign.md).
campaign:
  description: "Seed faults x sizes x seeds x bulk-modulus / friction mismatch, FTC on/off, kappa sweep"
  duration: 15.0                  # s of sim time per run (7 s fault-free after calibration, 6 s faulty)
  seed: 2016                      # campaign seed (no random draws here: a grid)
  sampling: grid
  mismatch_design: one_at_a_time  # nominal, then each group at 0.8 and 1.2 alone
  transient: 2.0                  # s left out of the tracking RMSE (BELBIC learning from zero)
seeds: {range: [1, 10]}           # plant sensor-noise seeds
faults:
  additive:                       # Fig 11: +value on the position reading (the seed's case: 0.1 m)
    kind: step
    sensor: position
    magnitude: [0.05, 0.1, 0.15]  # m
    onset: 9.0                    # s
    reference: sine
  dead_sensor:                    # Fig 12: reading x gain (the seed's case: 0, a dead sensor)
    kind: gain
    sensor: position
    magnitude: [0.0, 0.15, 0.3]   # sensor gain
    onset: 9.0
    reference: saw
  degraded:                       # Fig 13: reading x gain (the seed's case: 0.7)
    kind: gain
    sensor: position
    magnitude: [0.6, 0.7, 0.8]    # sensor gain
    onset: 9.0
    reference: multistep
mismatch:                         # plant parameters x scale; the observer predicts with the nominal ones
  bulk_modulus:
    params: [bulk_modulus_max]    # beta_max of eq 3
    scale: [0.8, 1.2]
  friction:                       # Stribeck friction of eq 2: viscous, Coulomb and static terms, both directions
    params: [viscous_up, viscous_down, coulomb_up, coulomb_down, stiction_up, stiction_down]
    scale: [0.8, 1.2]
references:                       # the scenarios' trajectories (config/scenarios/*.yaml)
  sine: {type: sine}
  saw: {type: saw}
  multistep: {type: multistep, multistep: {levels: [0.25, 0.30, 0.25, 0.20], hold_time: 2.0}}
ftc: [true, false]                # every configuration with and without FTC (pairs for the RMSE ratio)
detector:
  kappa: {geomspace: [0.003, 0.3, 50]}  # m, 50 thresholds evaluated on each run's d^s in one pass
  persistence: [1, 5, 20]         # samples above kappa before the flag rises
  target_false_alarm_rate: 5.0    # per hour of fault-free operation (the recommendation's target)
