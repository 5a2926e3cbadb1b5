# Cloth folding (the paper's third task): two arms grasp the near corners of a cloth together,
# lift them and lay them on the far corners, in lock-step (every fold stage is synchronised).
task: cloth_folding
description: Fold a cloth in half with two arms moving together.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  cloth:
    shape: cloth
    size: [0.30, 0.24]
    position: [[0.40, 0.48], [-0.03, 0.03], 0.002]
    color: teal
    keypoints:
      c1: [-0.15, -0.12, 0]
      c2: [-0.15, 0.12, 0]
      c3: [0.15, 0.12, 0]
      c4: [0.15, -0.12, 0]

plan:
  - id: fold
    action: fold
    args: ['?a', '?b', cloth.c1, cloth.c2, cloth.c4, cloth.c3]

success:
  - distance(cloth.c1, cloth.c4) <= 0.03
  - distance(cloth.c2, cloth.c3) <= 0.03
