# docs/tutorial.md, step 1: two arms, two blocks, each arm moves the block on its side.
task: tutorial_step1
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, -0.25, 0.025], color: red}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, 0.25, 0.025], color: blue}
plan:
  - {id: move_red, action: pick_place, args: [left, red, [0.30, -0.10, 0.025]]}
  - {id: move_blue, action: pick_place, args: [right, blue, [0.30, 0.10, 0.025]]}
