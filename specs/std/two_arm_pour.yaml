# std's pour by one arm while the other moves a block.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_two_arm_pour
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  cup:
    shape: cup
    size: [0.035, 0.10]
    position: [[0.36, 0.42], [-0.30, -0.24], 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
  bowl:
    shape: cup
    size: [0.045, 0.10]
    position: [0.36, 0.03, 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
  red: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.45], [0.25, 0.32], 0.025]}

plan:
  - {id: pour, action: pour, args: [left, cup, bowl]}
  - {id: put_back, action: place, args: [left, cup, [0.38, -0.25, 0.05]], after: [pour]}
  - {id: move_red, action: pick_place, args: [right, red, [0.45, 0.20, 0.025]]}
success:
  - near(cup.base, [0.38, -0.25, 0.0], 0.02)
  - near(red.center, [0.45, 0.20, 0.025], 0.02)
