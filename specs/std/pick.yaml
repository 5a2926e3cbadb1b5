# std's pick alone: one arm comes down on a block and grasps it.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_pick
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, -0.22, 0.025]}
plan:
  - {id: take, action: pick, args: [left, blue]}
success:
  - near(blue.center, [0.40, -0.22, 0.025], 0.02)
