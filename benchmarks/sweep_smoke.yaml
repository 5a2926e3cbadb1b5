# Four short trials to check an executor end to end (serial against ray):
#   gocmpc sweep benchmarks/sweep_smoke.yaml --json serial.json
#   gocmpc sweep benchmarks/sweep_smoke.yaml --executor ray --workers 2 --json ray.json
name: smoke
world: kinematic
planners: [goc]
seeds: 0-1
specs:
  - ../specs/block_stacking.yaml
  - ../specs/cloth_folding.yaml
