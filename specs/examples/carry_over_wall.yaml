# Carry a block over a fixed wall onto a mat, keeping it at least 16 cm up (its underside
# 3.5 cm over the wall's 10 cm top) for the whole carry: a path constraint on the edges of
# the carry. The mat is pushed 5 cm while the block is on its way: the put follows the mat.
# Meanwhile the other arm moves a second block out of the way on its own side.
# The cube starts at least 13.5 cm from the wall's face: the open gripper is 15 cm across
# its fingers along y and keeps 3 cm from the wall, so at y -0.25 (first version, seed 1)
# it could not come down on the cube ("no progress for 40 cycles ... grasp not reached").
task: carry_over_wall
description: Lift a block over a wall onto a mat that moves, while the other arm tidies.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  cube:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.38, 0.44], [-0.34, -0.29], 0.025], color: red}
  wall:  {shape: box, size: [0.24, 0.03, 0.10], position: [0.40, -0.14, 0.05], fixed: true, color: grey}
  mat:   {shape: box, size: [0.12, 0.12, 0.01], position: [[0.38, 0.42], [0.0, 0.04], 0.005], color: white}
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.30, 0.36], [0.26, 0.32], 0.025], color: green}

actions:
  - name: carry_high
    doc: ?a picks o, lifts it to `over`, carries it to above target never letting it sink
      below `over`, and puts it at target.
    params: ['?a: agent', 'o: object', 'target: vector', 'over: number',
             'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?a']
        waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']
      - name: grasp
        agents: ['?a']
        waypoint: ['at(?a.ee, o.center)']
        grasp: [o]
      - name: lift
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['height(o.center) >= over + 0.02']
      - name: carry
        agents: ['?a']
        path: ['holding(?a, o)', 'height(o.center) >= over']
        waypoint: ['near(o.center, target + [0, 0, over + 0.02 - target[2]], 0.01)']
      - name: put
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, target)']
        release: [o]
      - name: retreat
        agents: ['?a']
        waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']

plan:
  - {id: over_wall, action: carry_high, args: ['?a', cube, 'mat.center + [0, 0, 0.03]', 0.16]}
  - {id: tidy, action: pick_place, args: ['?g', green, [0.25, 0.20, 0.025]]}

distinct: ['?a', '?g']

disturbances:
  - {kind: push, target: mat, on: complete over_wall.lift, delay: 0.3, delta: [0.0, 0.05, 0.0]}

success:
  - near(cube.center, mat.center + [0, 0, 0.03], 0.02)
  - near(green.center, [0.25, 0.20, 0.025], 0.02)
