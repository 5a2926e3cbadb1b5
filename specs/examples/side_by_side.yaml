# Two arms each pick a block on their own side and set them down side by side at one spot
# in the middle of the table at the same moment (`order: ... = ...`), like two hands
# placing a pair. The centres are 20 cm apart. With the blocks touching (6 cm apart)
# validate accepted the spec but the run stopped at 0.95 s with "no feasible waypoint
# solution" (the synchronised put keeps the tool centres min_agent_distance, 0.12 m, apart);
# 14 cm apart, the right arm gave way to the left every 6 s until the 120 s time limit
# (the open grippers are 15 cm across along y, plus the 3 cm collision margin).
task: side_by_side
description: Each arm picks a block; both put them down next to each other simultaneously.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.32, 0.42], [-0.30, -0.22], 0.025], color: red}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.32, 0.42], [0.22, 0.30], 0.025], color: blue}

plan:
  - {id: red_down, action: pick_place, args: [left, red, [0.42, -0.10, 0.025]]}
  - {id: blue_down, action: pick_place, args: [right, blue, [0.42, 0.10, 0.025]]}

order:
  - red_down.put = blue_down.put

success:
  - near(red.center, [0.42, -0.10, 0.025], 0.02)
  - near(blue.center, [0.42, 0.10, 0.025], 0.02)
