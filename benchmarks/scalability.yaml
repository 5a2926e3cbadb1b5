# The paper's scalability table: the N-block / M-arm stacking family (gocmpc/spec/families.py)
# at the paper's sizes, GoC, seeds 0-4, kinematic world. The paper's (11, 2) is missing: the
# family puts towers of at most three only where both arms reach, and two arms share three
# such spots (at most 9 blocks); `gocmpc bench stacking --set blocks=11 --set arms=2` says so.
#
#   gocmpc sweep benchmarks/scalability.yaml --json scalability.json
#   gocmpc sweep benchmarks/scalability.yaml --executor ray --json scalability-ray.json
name: scalability
world: kinematic
time_limit: 90
planners: [goc]
seeds: 0-4
specs:
  - family: stacking
    params:
      - {blocks: 5, arms: 2}
      - {blocks: 8, arms: 2}
      - {blocks: 5, arms: 3}
      - {blocks: 8, arms: 3}
      - {blocks: 11, arms: 3}
      - {blocks: 5, arms: 4}
      - {blocks: 8, arms: 4}
      - {blocks: 11, arms: 4}
