# std's stack: one arm puts a block on a spot, then another block on it.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_stack
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.50], [-0.30, -0.20], 0.025]}
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.30, 0.36], [0.06, 0.12], 0.025]}
plan:
  - {id: base, action: pick_place, args: [left, blue, [0.42, -0.05, 0.025]]}
  - {id: top, action: stack, args: [left, green, blue], after: [base]}
success:
  - near(green.center, blue.center + [0, 0, 0.05], 0.015)
