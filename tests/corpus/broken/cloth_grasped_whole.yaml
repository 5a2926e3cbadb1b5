task: t
agents:
  left: {kind: ur5e}
objects:
  cloth:
    shape: cloth
    size: [0.3, 0.2]
    position: [0.4, 0, 0.002]
    keypoints: {center: [0, 0, 0], c1: [-0.15, -0.1, 0], c2: [0.15, 0.1, 0]}
plan:
  - {id: lift, action: pick, args: ['?a', cloth]}
