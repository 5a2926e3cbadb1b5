# Shared tower (an interaction task, issue 10): both arms build one tower at the centre of
# the table, in turns: left puts red on the base block, right puts green on red, left puts
# yellow on green. Each carry starts as soon as the block below is put, so one arm comes in
# over the tower while the other is still leaving it.
task: shared_tower
description: Both arms place blocks on one tower in the middle of the table.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  base:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.39, 0.41], [-0.01, 0.01], 0.025]
    color: grey
  red:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.35, 0.45], [-0.30, -0.22], 0.025]
    color: red
  green:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.35, 0.45], [0.22, 0.30], 0.025]
    color: green
  yellow:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [[0.25, 0.30], [-0.30, -0.22], 0.025]
    color: yellow

plan:
  - {id: red_on_base, action: stack, args: [left, red, base]}
  - {id: green_on_red, action: stack, args: [right, green, red]}
  - {id: yellow_on_green, action: stack, args: [left, yellow, green]}

order:
  - red_on_base.put < green_on_red.carry
  - green_on_red.put < yellow_on_green.carry

success:
  - near(red.center, base.center + [0, 0, 0.05], 0.015)
  - near(green.center, red.center + [0, 0, 0.05], 0.015)
  - near(yellow.center, green.center + [0, 0, 0.05], 0.015)
