# Handover (an interaction task, issue 10): the left arm picks a bar on its side by one end
# and holds it out at the centre of the table; the right arm comes down over the other end,
# takes it and puts it down on its own side. The exchange is written here as ordered stages
# (std's `handover` does it in one stage: specs/std/handover.yaml): both arms arrive
# together (right above the bar); right comes down and left lets go; then right closes on the
# bar (which drops for about one control cycle, ~1 cm, between the two). The grips are 24 cm
# apart along a 30 cm bar; with them closer the taker's wrist and forearm come down over the
# giver's wrist (the controller's body model then finds no collision-free exchange). Which
# end the giver holds matters for this arm layout: here the far end (x = +0.12); a right-to-
# left mirror of this file needs the giver at the near end (measured in session 8).
task: handover
description: One arm hands a bar to the other at the centre of the table.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [[0.38, 0.42], [-0.27, -0.23], 0.02]
    color: orange
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}

actions:
  - name: pick_by
    doc: ?a comes down on keypoint k of o from above and grasps o there.
    params: ['?a: agent', 'o: object', 'k: keypoint', 'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?a']
        waypoint: ['offset(?a.ee, k, [0, 0, clearance])']
      - name: grasp
        agents: ['?a']
        waypoint: ['at(?a.ee, k)']
        grasp: [o]
  - name: give
    doc: ?a, holding o, brings it to meet while ?b comes over o's keypoint k and down to it;
      ?a lets go; ?b takes it.
    params: ['?a: agent', '?b: agent', 'o: object', 'k: keypoint', 'meet: vector',
             'clearance: number = 0.08']
    stages:
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'offset(?b.ee, k, [0, 0, clearance])']
      - name: reach
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'at(?b.ee, k)']
        release: ['?a: o']
      - name: take
        agents: ['?b']
        waypoint: ['at(?b.ee, k)']
        grasp: [o]

plan:
  - {id: fetch, action: pick_by, args: [left, bar, bar.far_end]}
  - {id: exchange, action: give, args: [left, right, bar, bar.near_end, [0.40, 0.0, 0.20]],
     after: [fetch]}
  - {id: put_down, action: place, args: [right, bar, [0.40, 0.25, 0.02]], after: [exchange]}

success:
  - near(bar.center, [0.40, 0.25, 0.02], 0.02)

settings:
  min_agent_distance: 0.09
