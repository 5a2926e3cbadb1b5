# Pick-and-pour (the paper's second task): one arm fetches the target cup and holds it out,
# the other fetches the full cup and pours into it where they meet; then both set down.
# The meeting point is not given: the waypoint problem chooses it for both arms at once.
task: pick_and_pour
description: Two arms meet to pour from one cup into another.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: xyz_tilt, start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], dof: xyz_tilt, start: [0.30, 0.35, 0.30]}

objects:
  cup:
    shape: cup
    size: [0.035, 0.10]
    position: [[0.35, 0.55], [-0.35, -0.20], 0.05]
    color: orange
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
  target:
    shape: cup
    size: [0.045, 0.10]
    position: [[0.35, 0.55], [0.20, 0.35], 0.05]
    color: white
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}

actions:
  - name: pour_held
    doc: ?a tips cup into the cup that ?b holds out; both arrive together.
    params: ['?a: agent', '?b: agent', 'cup: object', 'into: object', 'angle: number = 2.0']
    stages:
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, cup)', 'holding(?b, into)']
        waypoint:
          - offset(cup.rim, into.rim, [0, 0, 0.15])
          - tilt(cup.rim - cup.base, 0, 0.1)
          - tilt(into.rim - into.base, 0, 0.1)
          - height(into.base) >= 0.15
      - name: tip
        agents: ['?a', '?b']
        path: ['holding(?a, cup)', 'holding(?b, into)']
        waypoint:
          - offset(cup.rim, into.rim, [0, 0, 0.05], 0.01)
          - tilt(cup.rim - cup.base, angle, 0.15)
          - tilt(into.rim - into.base, 0, 0.1)
      - name: upright
        agents: ['?a']
        path: ['holding(?a, cup)']
        waypoint:
          - tilt(cup.rim - cup.base, 0, 0.1)
          - height(cup.base) >= 0.15

plan:
  - {id: fetch_target, action: pick, args: ['?b', target]}
  - {id: fetch_cup, action: pick, args: ['?a', cup]}
  - id: pour
    action: pour_held
    args: ['?a', '?b', cup, target]
    after: [fetch_target, fetch_cup]
  - id: set_target
    action: place
    args: ['?b', target, [0.45, 0.12, 0.05]]
    after: [pour.tip]
  - id: set_cup
    action: place
    args: ['?a', cup, [0.45, -0.15, 0.05]]
    after: [pour.upright, set_target.put]

success:
  - near(target.base, [0.45, 0.12, 0.0], 0.02)
  - near(cup.base, [0.45, -0.15, 0.0], 0.02)

settings:
  # the arms meet to pour: let their tool points come closer than the default 0.12 m
  min_agent_distance: 0.10
