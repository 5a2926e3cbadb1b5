# Relay across three arms: left picks a bar and hands it to the arm across the table (far),
# far carries it over to the right side and hands it to right, right puts it down.
# The first exchange is std's handover; the second starts with the giver already holding
# the bar, so it is this spec's own `pass_on` (std's meet/exchange stages without the pick).
# Written from the docs only (session 11). Validate: passed at the 1st attempt (and
# `validate --feasibility --seeds 0-4`). The path relation `height(o.center) >= high` of
# pass_on's meet lands on the `after` edge first.exchange -> second.meet and is monitored
# there (the bar stayed 15.7-20 cm high). Results: kinematic seeds 0-4 and PyBullet seeds 0-4
# all success (done 6.4-6.6 s), no path violation, no contact.
task: relay3
description: A bar passed left -> far -> right, then put down on the right.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
  far:   {kind: ur5e, base: [1.0, 0.0, 0.0, 0.0, 0.0, 3.14159], start: [0.75, 0.0, 0.30]}

objects:
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [[0.38, 0.42], [-0.30, -0.26], 0.02]
    color: orange
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}

actions:
  - name: pass_on
    doc: ?a, already holding o, brings o's centre to meet, keeping it high; ?b comes down on
      keypoint take; ?a lets go and ?b closes, both at rest.
    params: ['?a: agent', '?b: agent', 'o: object', 'meet: vector', 'take: keypoint',
             'clearance: number = 0.08', 'high: number = 0.12']
    stages:
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, o)', 'height(o.center) >= high']
        waypoint: ['at(o.center, meet)', 'offset(?b.ee, take, [0, 0, clearance])']
      - name: exchange
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'at(?b.ee, take)']
        release: ['?a: o']
        grasp: ['?b: o']
        dwell: 0.2

plan:
  - {id: first, action: handover,
     args: [left, far, bar, [0.55, -0.12, 0.20], bar.near_end, bar.far_end]}
  - {id: second, action: pass_on, args: [far, right, bar, [0.55, 0.12, 0.20], bar.near_end],
     after: [first]}
  - {id: put_down, action: place, args: [right, bar, [0.40, 0.28, 0.02]], after: [second]}

success:
  - near(bar.center, [0.40, 0.28, 0.02], 0.02)

settings:
  min_agent_distance: 0.09
