# Swap blocks (an interaction task, issue 10): each arm carries the block on its own side of
# the table to the far side of the other arm's, at the same time, so the two carries cross in
# the middle of the table (red's and blue's straight paths meet at about [0.375, 0, z]).
# The agents are fixed (no ?a): the point is that both move at once through the same place.
task: swap_blocks
description: Two arms swap two blocks across the table; their paths cross in the middle.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  red:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.29, 0.31], [-0.17, -0.13], 0.025]
    color: red
  blue:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.29, 0.31], [0.13, 0.17], 0.025]
    color: blue

plan:
  - {id: red_across, action: pick_place, args: [left, red, [0.45, 0.15, 0.025]]}
  - {id: blue_across, action: pick_place, args: [right, blue, [0.45, -0.15, 0.025]]}

success:
  - near(red.center, [0.45, 0.15, 0.025], 0.02)
  - near(blue.center, [0.45, -0.15, 0.025], 0.02)
