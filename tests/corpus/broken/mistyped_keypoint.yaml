# a keypoint argument misspelt (far_edn for far_end); the step naming it in after: must not add "unknown step"
task: t
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  brick:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [0.40, -0.25, 0.02]
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}
plan:
  - {id: give, action: handover, args: [left, right, brick, [0.40, 0.0, 0.20], brick.far_edn, brick.near_end]}
  - {id: put, action: place, args: [right, brick, [0.40, 0.25, 0.02]], after: [give]}
settings:
  min_agent_distance: 0.09
