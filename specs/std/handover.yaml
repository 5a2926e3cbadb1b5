# std's one-stage handover: left gives the bar to right at the centre, right puts it down. The grips (the bar's ends) are 24 cm apart, more than min_agent_distance.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_handover
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [[0.38, 0.42], [-0.27, -0.23], 0.02]
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}

plan:
  - {id: give, action: handover,
     args: [left, right, bar, [0.40, 0.0, 0.20], bar.far_end, bar.near_end]}
  - {id: put_down, action: place, args: [right, bar, [0.40, 0.25, 0.02]], after: [give]}
success:
  - near(bar.center, [0.40, 0.25, 0.02], 0.02)
settings:
  min_agent_distance: 0.09
