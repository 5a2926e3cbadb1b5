# The pen is one rigid object (ReKep's metadata does not say which keypoints share an
# object); the holder's rim keypoints 3-6 are left to the importer (points).
objects:
  pen:
    shape: point
    size: [0.01]
    position: [0.40, 0.0, 0.02]
    keypoints: {kp0: [0, -0.10, 0], kp1: [0, 0, 0], kp2: [0, 0.10, 0]}
