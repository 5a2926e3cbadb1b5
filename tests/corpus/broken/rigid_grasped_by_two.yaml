task: t
agents:
  left: {kind: ur5e}
  right: {kind: ur5e, base: [0, 1, 0]}
objects:
  bar:
    size: [0.04, 0.4, 0.04]
    position: [0.4, 0.5, 0.02]
    keypoints: {center: [0, 0, 0], l: [0, -0.15, 0], r: [0, 0.15, 0]}
actions:
  - name: co_carry
    params: ['?a: agent', '?b: agent', 'o: object']
    stages:
      - name: grab
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, o.l)', 'at(?b.ee, o.r)']
        grasp: ['?a: o', '?b: o']
      - name: put
        agents: ['?a', '?b']
        waypoint: ['offset(o.center, [0.5, 0.5, 0.02], [0, 0, 0])']
        release: ['?a: o', '?b: o']
plan:
  - {id: carry, action: co_carry, args: ['?a', '?b', bar]}
