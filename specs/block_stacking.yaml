# Block stacking (the paper's first task): two UR5e arms build a three-block tower.
# Blue goes to the tower spot, red on blue, green on red. Who moves which block is left
# to the optimiser (?r, ?g, ?b); red and green can be picked while blue is still moving.
task: block_stacking
description: Stack three blocks into a tower with two arms.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: xyz_yaw, start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], dof: xyz_yaw, start: [0.30, 0.35, 0.30]}

objects:
  blue:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.35, 0.55], [-0.30, -0.15], 0.025]
    color: blue
  red:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.35, 0.55], [0.15, 0.30], 0.025]
    color: red
  green:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.50, 0.60], [-0.05, 0.05], 0.025]
    color: green

plan:
  - id: blue_to_spot
    action: pick_place
    args: ['?b', blue, [0.33, 0.0, 0.025]]
  - id: red_on_blue
    action: stack
    args: ['?r', red, blue]
  - id: green_on_red
    action: stack
    args: ['?g', green, red]

order:
  - blue_to_spot.retreat < red_on_blue.carry
  - red_on_blue.retreat < green_on_red.carry

success:
  - near(blue.center, [0.33, 0.0, 0.025], 0.02)
  - near(red.center, blue.center + [0, 0, 0.05], 0.015)
  - near(green.center, red.center + [0, 0, 0.05], 0.015)
