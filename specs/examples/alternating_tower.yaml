# A three-block tower built by two arms taking turns, bottom block first: one arm brings
# green to the tower spot, the other puts yellow on it, and the first (or whichever is not
# the middle block's arm) puts red on top. Unlike shared_tower.yaml there is no base block
# already in place and the arms are not fixed: `distinct` makes consecutive blocks go to
# different arms, the optimiser chooses who starts.
task: alternating_tower
description: Two arms take turns building a green-yellow-red tower at the table's centre.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  green:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.30, 0.40], [0.20, 0.28], 0.025], color: green}
  yellow: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.45], [-0.28, -0.20], 0.025], color: yellow}
  red:    {shape: box, size: [0.05, 0.05, 0.05], position: [[0.50, 0.56], [0.12, 0.20], 0.025], color: red}

plan:
  - {id: bottom, action: pick_place, args: ['?g', green, [0.42, 0.0, 0.025]]}
  - {id: middle, action: stack, args: ['?y', yellow, green]}
  - {id: top, action: stack, args: ['?r', red, yellow]}

distinct:
  - ['?g', '?y']
  - ['?y', '?r']

order:
  - bottom.retreat < middle.carry
  - middle.retreat < top.carry

success:
  - near(green.center, [0.42, 0.0, 0.025], 0.02)
  - near(yellow.center, green.center + [0, 0, 0.05], 0.015)
  - near(red.center, yellow.center + [0, 0, 0.05], 0.015)
