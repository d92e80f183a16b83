# Identification run for `eha identify` (docs/identification.md): no fault, the closed loop (BELBIC) follows
# raised-cosine ramps of different heights in both directions, so the piston moves at many speeds up and
# down (viscous and Coulomb friction apart), stops between ramps (the load alone holds the pressures) and
# the pump line switches between the extension and retraction valve pairs (pressure transients: bulk
# modulus). Inside the feasible envelope (docs/model.md): retraction ramps of <= 0.05 m in 1.2 s peak at
# 0.065 m/s (limit 0.08 m/s, relief at ~0.09 m/s), extension ramps of <= 0.12 m at 0.16 m/s (limit 0.30).
scenario:
  description: "identification: ramps of many heights up and down, rests in between, no fault"
  duration: 30.0
  seed: 11
  variants:
    excite: {}
controller:
  ros__parameters:
    reference:
      type: multistep
      multistep:
        levels: [0.25, 0.32, 0.28, 0.40, 0.35, 0.37, 0.32, 0.27, 0.22, 0.30, 0.26, 0.21]
        hold_time: 1.5
        transition_time: 1.2
        repeat: true
