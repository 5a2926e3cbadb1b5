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
    # angle: the pour, past it, held for `dwell` s while the liquid runs out (tipped and
    # turned back at once, the cup was rising again while the particles left: 0 of 30 in
    # the target). The spout point rim + 0.33 (rim - base) lies on the axis 3.3 cm past the
    # rim. Where the stream lands (python benchmarks/pour_map.py, a scripted pour in
    # PyBullet): with the spout 7 cm over the target's rim, every particle lands inside for
    # spout offsets -3 to 0 cm along the pour (+x) and none at +1.5 cm (the stream clears
    # the far wall), at any tip angle from 1.8 to 1.95 rad; at 5 cm the band is -1.5 to
    # +1.5 cm. So the spout aims 1.5 cm short of the centre, 7 cm up (the open palm, in
    # front of the mouth of a top-grasped cup, keeps it from coming lower). At the meeting
    # the spout is 9 cm over the rim: leaning 1.0 rad at 7 cm (the first version), the
    # cup's lower wall went through the target's rim ~1 cm below its top. tilt() says how
    # far the cup's axis leans from vertical, not which way: the pour runs along +x (the
    # spout's offset is measured along it), so `dot(cup.rim - cup.base, [1, 0, 0]) >= 0.05`
    # (the axis is 10 cm long; its x part is 9-10 cm at lean and angle) forbids the mirror
    # image, tipped toward -x. That one is as short in the waypoint problem, and at 10 mm
    # tracker noise the first plan took it at seeds 2, 3, 4 and 9 (clean, by chance, none):
    # the spout's 1.5 cm short of the centre is then 1.5 cm past it along the stream, and the
    # wrist, over the target, is held off it by the collision rows, the spout 3-4 cm aside:
    # 0 and 2 of 30 particles in the target, or a tip that never completes.
    params: ['?a: agent', 'cup: object', 'into: object', 'angle: number = 1.85',
             'lean: number = 1.2']
    stages:
      - name: meet
        agents: ['?a']
        path: ['holding(?a, cup)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [-0.015, 0, 0.09], 0.01)
          - tilt(cup.rim - cup.base, lean, 0.15)
          - dot(cup.rim - cup.base, [1, 0, 0]) >= 0.05
          - ?a.roll == 0
          - ?a.yaw == 0
      - name: tip
        agents: ['?a']
        dwell: 2.0
        path: ['holding(?a, cup)']
        waypoint:
          - offset(cup.rim + 0.33 * (cup.rim - cup.base), into.rim, [-0.015, 0, 0.07], 0.01)
          - tilt(cup.rim - cup.base, angle, 0.1)
          - dot(cup.rim - cup.base, [1, 0, 0]) >= 0.05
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
    args: ['?a', cup, [0.36, -0.22, 0.05]]
    after: [pour.upright]

success:
  - height(target.base) <= 0.01
  - inside(target.base, [0.29, -0.05, -0.01], [0.43, 0.11, 0.01])
  - near(cup.base, [0.36, -0.22, 0.0], 0.02)
