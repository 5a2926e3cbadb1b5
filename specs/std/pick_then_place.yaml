# std's pick, then place: one arm moves a block in two steps.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_pick_then_place
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.50], [-0.30, -0.15], 0.025]}
plan:
  - {id: take, action: pick, args: [left, blue]}
  - {id: put, action: place, args: [left, blue, [0.40, 0.0, 0.025]], after: [take]}
success:
  - near(blue.center, [0.40, 0.0, 0.025], 0.02)
