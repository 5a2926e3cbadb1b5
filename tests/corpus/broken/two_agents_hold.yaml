task: t
agents:
  left: {kind: ur5e}
  right: {kind: ur5e, base: [0, 1, 0]}
objects:
  bar:
    size: [0.4, 0.04, 0.04]
    position: [0.4, 0.5, 0.02]
    keypoints: {center: [0, 0, 0], l: [-0.15, 0, 0], r: [0.15, 0, 0]}
actions:
  - name: take
    params: ['?a: agent', 'k: keypoint']
    stages:
      - {name: grab, agents: ['?a'], waypoint: ['at(?a.ee, k)'], grasp: [k]}
plan:
  - {id: hold_left, action: take, args: ['?a', bar.l]}
  - {id: hold_right, action: take, args: ['?b', bar.r], after: [hold_left]}
