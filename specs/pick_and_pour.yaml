# Pick-and-pour (the paper's second task): one arm fetches the target cup and holds it out,
# the other fetches the full cup and pours into it where they meet; then both set down.
# The meeting point is not given: the waypoint problem chooses it for both arms at once.
# Only the pouring arm tilts; the holder keeps the target level (dof xyz) and stays under
# the cup until the pourer has stood it up again, so nothing poured late misses.
task: pick_and_pour
description: Two arms meet to pour from one cup into another.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: xyz_tilt, start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], dof: xyz, start: [0.30, 0.35, 0.30]}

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
    # lean: the tilt at the meeting, short of spilling (the particles leave at ~1.65 rad);
    # angle: the pour, past it, so that they leave near the end of the short tip motion.
    # The spout point rim + 0.33 (rim - base) lies on the axis 3.3 cm past the rim: held
    # over the target's rim it puts the rim ~3 cm back from where the stream, leaving
    # sideways over the low lip, comes down.
    params: ['?a: agent', '?b: agent', 'cup: object', 'into: object', 'angle: number = 1.95',
             'lean: number = 1.0']
    stages:
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, cup)', 'holding(?b, into)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [0, 0, 0.07], 0.01)
          - tilt(cup.rim - cup.base, lean, 0.15)
          - tilt(into.rim - into.base, 0, 0.1)
          - height(into.base) >= 0.15
      - name: tip
        agents: ['?a', '?b']
        path: ['holding(?a, cup)', 'holding(?b, into)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [0, 0, 0.05], 0.01)
          - tilt(cup.rim - cup.base, angle, 0.1)
          - tilt(into.rim - into.base, 0, 0.1)
      - name: upright
        agents: ['?a', '?b']
        path: ['holding(?a, cup)', 'holding(?b, into)']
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
    after: [pour.upright]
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
