# docs/tutorial.md, reading a failure: a wipe whose stroke must stay within 1 cm of the table.
# In PyBullet the tool (TCP) cannot go below 2.1 cm (the finger tips reach 2 cm below it:
# benchmarks/tool_floor.py), so `down` never completes; with `height(?a.ee) <= 0.03` and the
# stroke at 2.5 cm it runs to success.
task: wipe
agents:
  arm: {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.40, -0.25, 0.20]}
actions:
  - name: wipe
    doc: ?a comes down at from and strokes to to, staying within `within` of the table.
    params: ['?a: agent', 'from: vector', 'to: vector', 'within: number']
    stages:
      - name: down
        agents: ['?a']
        waypoint: ['at(?a.ee, from)']
      - name: stroke
        agents: ['?a']
        path: ['height(?a.ee) <= within']
        waypoint: ['at(?a.ee, to)']
plan:
  - {id: w, action: wipe, args: [arm, [0.45, -0.25, 0.01], [0.45, 0.10, 0.01], 0.01]}
