# Ablation of the controller settings that trade cycle time against plan quality, one at a
# time against the spec's own settings ({}): assignment hysteresis, assignment candidates
# solved per cycle, and the short horizon's length (steps of settings.dt).
#
#   gocmpc sweep benchmarks/ablation.yaml --json ablation.json
name: ablation
world: kinematic
time_limit: 90
planners: [goc]
seeds: 0-4
specs:
  - ../specs/block_stacking.yaml
  - family: stacking
    params: [{blocks: 8, arms: 3}]
settings:
  - {}
  - {hysteresis: 0.0}
  - {hysteresis: 0.3}
  - {candidates: 1}
  - {candidates: 8}
  - {horizon: 5}
  - {horizon: 20}
