# std's pick, place, pick_place and stack in one two-arm plan; the optimiser assigns the arms.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_two_arm_blocks
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  red:   {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.50], [0.15, 0.30], 0.025]}
  blue:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.50], [-0.30, -0.15], 0.025]}
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.52, 0.58], [-0.04, 0.04], 0.025]}

plan:
  - {id: base, action: pick_place, args: ['?b', blue, [0.40, 0.0, 0.025]]}
  - {id: top, action: stack, args: ['?r', red, blue], after: [base.retreat]}
  - {id: grab, action: pick, args: ['?g', green]}
  - {id: drop, action: place, args: ['?g', green, [0.24, -0.12, 0.025]], after: [grab]}
success:
  - near(red.center, blue.center + [0, 0, 0.05], 0.015)
  - near(green.center, [0.24, -0.12, 0.025], 0.02)
