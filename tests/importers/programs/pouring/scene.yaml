# The teapot (handle kp0, spout kp1, lid kp2) is one rigid object; the cup opening (kp3)
# is a fixture.
objects:
  teapot:
    shape: point
    size: [0.01]
    position: [0.40, 0.20, 0.10]
    keypoints: {kp0: [0, 0, 0], kp1: [0, 0.12, 0.02], kp2: [0, 0.06, 0.06]}
  cup:
    shape: cup
    size: [0.04, 0.08]
    position: [0.55, -0.10, 0.0]
    keypoints: {kp3: [0, 0, 0.08]}
    fixed: true
