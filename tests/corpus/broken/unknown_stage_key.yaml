task: t
agents:
  left: {kind: ur5e}
objects:
  red: {position: [0.4, 0, 0.025]}
actions:
  - name: touch
    params: ['?a: agent', 'o: object']
    stages:
      - name: reach
        agents: ['?a']
        waypoints: ['at(?a.ee, o.center)']
plan:
  - {id: poke, action: touch, args: ['?a', red]}
