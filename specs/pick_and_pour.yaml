# Pick-and-pour (the paper's second task): the cups start far apart, each within reach of one
# arm only. One arm fetches the empty target cup and sets it down in the middle of the table,
# on a spot the waypoint problem chooses for both arms at once; the other fetches the full cup
# and pours into the target there; then it sets its cup down.
# The target is set down, not held out: grasped from above (the only grasp the arms have), a
# cup's mouth is under the holding gripper's palm and wrist, so a pourer coming over it would
# have to put its own cup and wrist where the holder's are (measured with the arms' body
# model: 4-7 cm deep). Only the pouring arm tilts, and about the axis of its fingers (world
# y, pitch): tipped about x, one finger swings under the cup and over the target's rim.
task: pick_and_pour
description: Two arms bring two cups together and pour from one into the other.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}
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
  - name: bring
    doc: ?b fetches cup o and sets it down upright inside the box [lower, upper] (its base).
    params: ['?b: agent', 'o: object', 'lower: vector', 'upper: vector',
             'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?b']
        waypoint: ['offset(?b.ee, o.center, [0, 0, clearance])']
      - name: grasp
        agents: ['?b']
        waypoint: ['at(?b.ee, o.center)']
        grasp: [o]
      - name: carry
        agents: ['?b']
        path: ['holding(?b, o)']
        waypoint: ['inside(o.base, lower, upper)', 'height(o.base) >= clearance']
      - name: put
        agents: ['?b']
        path: ['holding(?b, o)']
        waypoint: ['inside(o.base, lower, upper)', 'height(o.base) <= 0.003']
        release: [o]
      - name: retreat
        agents: ['?b']
        waypoint: ['offset(?b.ee, o.center, [0, 0, clearance])']

  - name: pour_into
    doc: ?a tips cup, which it holds, into the cup into standing on the table.
    # lean: the tilt over the target, short of spilling (the particles leave at ~1.65 rad);
    # angle: the pour, past it, so that they leave near the end of the short tip motion.
    # The spout point rim + 0.33 (rim - base) lies on the axis 3.3 cm past the rim: held
    # over the target's rim it puts the rim ~3 cm back from where the stream, leaving
    # sideways over the low lip, comes down. At the meeting the spout is 9 cm over the rim:
    # leaning 1.0 rad at 7 cm (the first version), the cup's lower wall went through the
    # target's rim ~1 cm below its top (the controller's cage model of the two cups said
    # so, and PyBullet measured 10 mm).
    params: ['?a: agent', 'cup: object', 'into: object', 'angle: number = 1.95',
             'lean: number = 1.2']
    stages:
      - name: meet
        agents: ['?a']
        path: ['holding(?a, cup)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [0, 0, 0.09], 0.01)
          - tilt(cup.rim - cup.base, lean, 0.15)
          - ?a.roll == 0
          - ?a.yaw == 0
      - name: tip
        agents: ['?a']
        path: ['holding(?a, cup)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [0, 0, 0.05], 0.01)
          - tilt(cup.rim - cup.base, angle, 0.1)
          - ?a.roll == 0
          - ?a.yaw == 0
      - name: upright
        agents: ['?a']
        path: ['holding(?a, cup)']
        waypoint:
          - tilt(cup.rim - cup.base, 0, 0.1)
          - height(cup.base) >= 0.15
          - ?a.roll == 0
          - ?a.yaw == 0

plan:
  - {id: fetch_target, action: bring,
     args: ['?b', target, [0.30, -0.04, 0.0], [0.42, 0.10, 0.2]]}
  - {id: fetch_cup, action: pick, args: ['?a', cup]}
  - id: pour
    action: pour_into
    args: ['?a', cup, target]
    after: [fetch_target, fetch_cup]
  - id: set_cup
    action: place
    args: ['?a', cup, [0.45, -0.2, 0.05]]
    after: [pour.upright]

success:
  - height(target.base) <= 0.01
  - inside(target.base, [0.29, -0.05, -0.01], [0.43, 0.11, 0.01])
  - near(cup.base, [0.45, -0.2, 0.0], 0.02)
