# std's pour alone (an arm with dof pose), then the cup set back down.
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py,
# benchmarks/std_library.py.
task: std_pour
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}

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

plan:
  - {id: pour, action: pour, args: [left, cup, bowl]}
  - {id: put_back, action: place, args: [left, cup, [0.38, -0.25, 0.05]], after: [pour]}
success:
  - near(cup.base, [0.38, -0.25, 0.0], 0.02)
