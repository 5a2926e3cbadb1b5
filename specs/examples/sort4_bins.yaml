# Sort four blocks into two trays: the red tray is on the left arm's side and only the left
# arm may put into it (`agents: [left]`); the blue blocks go into the blue tray, one by each
# arm (`distinct`), so the blue tray is in the middle of the table where both arms reach;
# three blocks start in a row in front of the left arm, one on the right arm's side.
# Written from the docs only (session 11). Validate: passed at the 1st attempt; the first
# version (blue tray at y 0.30, beside the right arm) failed `validate --feasibility`: with
# `distinct` one blue block must be put by left, which cannot reach that tray (0.90 m from
# its base) - the report named blue1_in.carry/put "cannot hold" but not the reach (fixed in
# this session: it now says "blue_tray.center is 0.90 m from left's base, beyond its reach").
# Results: kinematic seeds 0-4 (done 13.35-13.4 s) and PyBullet seeds 0-4 (13.45-13.65 s) all
# success, no path violation, no contact. With the trays tiled into thin capsules (commit
# 41ae044) PyBullet failed at every seed: left put blue1, then went on to red1's plan-earlier
# stages before its retreat and dragged blue1 off the tray sideways (the one fat tray capsule
# had pushed the gripper up first). Since the stage after a release comes first (commit
# ca5c257): kinematic seeds 0-4 (done 12.1-12.3 s) and PyBullet seeds 0-4 (12.0-12.3 s) all
# success, no path violation, no contact.
task: sort4_bins
description: Two red blocks into the red tray (left arm only), two blue blocks into the blue tray (one per arm).

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  red_tray:  {shape: box, size: [0.30, 0.16, 0.01], position: [0.40, -0.30, 0.005], fixed: true, color: red}
  blue_tray: {shape: box, size: [0.30, 0.16, 0.01], position: [0.40, 0.12, 0.005], fixed: true, color: blue}
  red1:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.29, 0.31], [-0.10, -0.08], 0.025], color: red}
  blue1: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.44, 0.46], [-0.10, -0.08], 0.025], color: blue}
  red2:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.59, 0.61], [-0.10, -0.08], 0.025], color: red}
  blue2: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.44, 0.46], [0.29, 0.31], 0.025], color: blue}

plan:
  - {id: red1_in, action: pick_place, args: ['?r', red1, 'red_tray.center + [-0.065, 0, 0.03]'], agents: [left]}
  - {id: red2_in, action: pick_place, args: ['?r', red2, 'red_tray.center + [0.065, 0, 0.03]'], agents: [left]}
  - {id: blue1_in, action: pick_place, args: ['?b1', blue1, 'blue_tray.center + [-0.065, 0, 0.03]']}
  - {id: blue2_in, action: pick_place, args: ['?b2', blue2, 'blue_tray.center + [0.065, 0, 0.03]']}

distinct: ['?b1', '?b2']

success:
  - inside(red1.center, [0.25, -0.38, 0.02], [0.55, -0.22, 0.05])
  - inside(red2.center, [0.25, -0.38, 0.02], [0.55, -0.22, 0.05])
  - inside(blue1.center, [0.25, 0.04, 0.02], [0.55, 0.20, 0.05])
  - inside(blue2.center, [0.25, 0.04, 0.02], [0.55, 0.20, 0.05])
