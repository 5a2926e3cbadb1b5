# std's pick_place alone.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_pick_place
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.30, 0.40], [-0.08, 0.08], 0.025]}
plan:
  - {id: move, action: pick_place, args: [left, green, [0.32, -0.25, 0.025]]}
success:
  - near(green.center, [0.32, -0.25, 0.025], 0.02)
