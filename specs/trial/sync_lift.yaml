# Synchronised lifting: two arms (chosen by the optimiser; `=` makes them different) pick a
# block each, raise both to 25 cm together (`lift_red.raise = lift_blue.raise`) and set them
# down together 30 cm apart (`lift_red.put = lift_blue.put`).
# Written from the docs only (trial session). Validate: passed at the 1st attempt.
# Results: kinematic seeds 0-4 all success (done 3.7-3.75 s; both raises and both puts complete
# in the same cycle); PyBullet seeds 0-2 all success (3.6-3.75 s, same). Workarounds: none.
task: sync_lift
description: Two arms pick a block each, raise them together to 25 cm, hold, and set them down together on new spots; which arm takes which block is left to the optimiser.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.36, 0.42], [-0.28, -0.22], 0.025], color: red}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.36, 0.42], [0.22, 0.28], 0.025], color: blue}

actions:
  - name: raise_and_set
    doc: ?a picks o, raises it to `up`, and sets it down at target.
    params: ['?a: agent', 'o: object', 'target: vector', 'up: number = 0.25', 'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?a']
        waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']
      - name: grasp
        agents: ['?a']
        waypoint: ['at(?a.ee, o.center)']
        grasp: [o]
      - name: raise
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['height(o.center) >= up']
      - name: put
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, target)']
        release: [o]
      - name: retreat
        agents: ['?a']
        waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']

plan:
  - {id: lift_red,  action: raise_and_set, args: ['?x', red,  [0.50, -0.15, 0.025]]}
  - {id: lift_blue, action: raise_and_set, args: ['?y', blue, [0.50, 0.15, 0.025]]}

order:
  - lift_red.raise = lift_blue.raise
  - lift_red.put = lift_blue.put

success:
  - near(red.center,  [0.50, -0.15, 0.025], 0.02)
  - near(blue.center, [0.50, 0.15, 0.025], 0.02)
