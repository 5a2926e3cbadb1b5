# Three arms, three blocks, a row along x in the middle of the table: each block starts near
# one arm and the optimiser chooses who brings which (`distinct` over all three variables).
# The third arm `far` stands across the table, its base turned by pi about z.
# Written from the docs only (trial session). Validate: passed at the 1st attempt (and
# `validate --feasibility --seeds 0-4` passed for both versions).
# Version 1 put the row 10 cm apart (x 0.36, 0.46, 0.56): it failed at every seed in both
# worlds (kinematic 0-4, PyBullet 0-2) with "no progress for 40 cycles: no agent moved and no
# node completed, though the waypoint problem is solved (the tracking does not get there: e.g.
# collision avoidance keeps the arm or what it carries out): <std>:37:14: error: second.put
# (waypoint): `at(o.center, target)` not reached (beyond its tolerance by 0.041-0.050 now)":
# the middle block, put last, could not come down between its two placed neighbours (4-5 cm
# gaps). The docs give the capsule sizes (docs/collisions.md: a held 5 cm cube reaches up to
# 2.2 cm past its faces, 3 cm margin to standing objects) but no rule for how close a put may
# come to a standing object, and the reason does not name the object in the way.
# Workaround (from specs/examples/sort_by_colour.goc, whose spots are 12 cm apart): 13 cm
# spacing (x 0.34, 0.47, 0.60). Results: kinematic seeds 0-4 all success (done 6.05-7.75 s);
# PyBullet seeds 0-2 all success (6.1-7.4 s); assignment left/right/far every time, one
# `yield` ("right gives way to left" at first.carry) per run.
task: three_arm_row
description: Three arms each bring one block to a row along x in the middle of the table; the optimiser picks who brings which, all three different.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
  far:   {kind: ur5e, base: [1.0, 0.0, 0.0, 0.0, 0.0, 3.14159], start: [0.75, 0.0, 0.30]}

objects:
  red:   {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.42], [-0.32, -0.26], 0.025], color: red}
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.35, 0.42], [0.26, 0.32], 0.025], color: green}
  blue:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.70, 0.76], [-0.05, 0.05], 0.025], color: blue}

plan:
  - {id: first,  action: pick_place, args: ['?a', red,   [0.34, 0.0, 0.025]]}
  - {id: second, action: pick_place, args: ['?b', green, [0.47, 0.0, 0.025]]}
  - {id: third,  action: pick_place, args: ['?c', blue,  [0.60, 0.0, 0.025]]}

distinct: ['?a', '?b', '?c']

success:
  - near(red.center,   [0.34, 0.0, 0.025], 0.02)
  - near(green.center, [0.47, 0.0, 0.025], 0.02)
  - near(blue.center,  [0.60, 0.0, 0.025], 0.02)
