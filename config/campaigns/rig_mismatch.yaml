# Rig mismatch (issue 25): does the diagnosis accuse healthy sensors when the plant is not the observer's model?
# The plant's bulk modulus (beta_max, eq 3) 0.6-1.4x, Stribeck friction 0.7-1.3x, load 0.5-1.5x, valve area
# 0.9-1.1x of config/plant_sim.yaml, each alone and all together, while the observer predicts with the nominal
# model (plant_params_file ""), as on a rig whose datasheet is off. Every run is scored on its sensor isolation
# (wrong isolations per hour, isolation rate and delay per pressure fault) and on the position flag.
# Mismatch points (campaign.mismatch_design, docs/campaign.md): one_at_a_time (nominal + each group alone at
# each of its levels: 1 + 4 + 4 + 4 + 2 = 15) and corners (every group at its lowest or highest level at once:
# 2^4 = 16) = 31 mismatch cases (a {latin_hypercube: n} design would add interior "together" points, but its
# continuous scales turn the per-level tables into quartile bins).
# Faults: fault-free on 8 noise seeds, and the fault catalogue's five pressure-sensor faults on each pressure
# sensor (config/scenarios/catalogue/sensor_faults.yaml, docs/faults.md: gain 0.5, step +5 bar, stuck,
# drift 20 bar/s, dropout 0.2 s; from 10 s on the catalogue's sine) on 2 seeds.
# 31 x (8 + 15 x 2) = 1178 runs of 15 s, FTC on (the deployed configuration). Sized from a pilot
# (0.69 core-s per 15 s run, docs/campaign.md "rig_mismatch"): ~7 min of tasks on 2 workers, <= 15 min wall.
# Run: eha campaign config/campaigns/rig_mismatch.yaml (docs/campaign.md).
campaign:
  description: "Plant-model mismatch (bulk modulus, friction, load, valve area) alone and together: isolation and position flag"
  duration: 15.0                  # s of sim time per run (8 s calibrated before the onset, 5 s after it)
  seed: 25                        # campaign seed (no random draws here: a grid)
  sampling: grid
  mismatch_design: [one_at_a_time, corners]
  transient: 2.0                  # s left out of the tracking RMSE (BELBIC learning from zero)
seeds: [1, 2]                     # noise seeds of the fault classes
faults:
  none: {kind: none, seeds: {range: [1, 8]}}   # fault-free runs: 8 noise seeds
  p1_gain_0.5: {kind: gain, sensor: p1, magnitude: 0.5, onset: 10.0}
  p1_step: {kind: step, sensor: p1, magnitude: 5.0e+5, onset: 10.0}          # Pa (+5 bar)
  p1_stuck: {kind: stuck, sensor: p1, onset: 10.0}
  p1_drift: {kind: ramp, sensor: p1, magnitude: 2.0e+6, onset: 10.0}         # Pa/s (20 bar/s)
  p1_dropout: {kind: dropout, sensor: p1, onset: 10.0, end: 10.2}
  p_head_gain_0.5: {kind: gain, sensor: p_head, magnitude: 0.5, onset: 10.0}
  p_head_step: {kind: step, sensor: p_head, magnitude: 5.0e+5, onset: 10.0}
  p_head_stuck: {kind: stuck, sensor: p_head, onset: 10.0}
  p_head_drift: {kind: ramp, sensor: p_head, magnitude: 2.0e+6, onset: 10.0}
  p_head_dropout: {kind: dropout, sensor: p_head, onset: 10.0, end: 10.2}
  p_rod_gain_0.5: {kind: gain, sensor: p_rod, magnitude: 0.5, onset: 10.0}
  p_rod_step: {kind: step, sensor: p_rod, magnitude: 5.0e+5, onset: 10.0}
  p_rod_stuck: {kind: stuck, sensor: p_rod, onset: 10.0}
  p_rod_drift: {kind: ramp, sensor: p_rod, magnitude: 2.0e+6, onset: 10.0}
  p_rod_dropout: {kind: dropout, sensor: p_rod, onset: 10.0, end: 10.2}
mismatch:                         # plant parameters x scale; the observer predicts with the nominal ones
  bulk_modulus:
    params: [bulk_modulus_max]    # beta_max of eq 3 (entrained air, temperature)
    scale: [0.6, 0.8, 1.2, 1.4]
  friction:                       # Stribeck friction of eq 2: viscous, Coulomb and static terms, both directions
    params: [viscous_up, viscous_down, coulomb_up, coulomb_down, stiction_up, stiction_down]
    scale: [0.7, 0.85, 1.15, 1.3]
  load:
    params: [load_force]          # the payload (20 kgf nominal)
    scale: [0.5, 0.75, 1.25, 1.5]
  valve_area:
    params: [valve_area]          # the check/relief valves' orifice area
    scale: [0.9, 1.1]
references:
  sine: {type: sine}              # the fault catalogue's trajectory
ftc: [true]                       # the deployed configuration (every detector figure from these runs)
detector:
  kappa: [0.02, 0.025, 0.03, 0.035, 0.04, 0.05, 0.07, 0.1]  # m; 0.03 = config/observer.yaml (seed Section 5.1.3)
  persistence: [1]                # config/observer.yaml
  target_false_alarm_rate: 5.0    # per hour (issue 25's bound)
