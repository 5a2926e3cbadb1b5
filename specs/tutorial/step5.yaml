# docs/tutorial.md, steps 2-5: a hand-over, an ordering, a disturbance and a success test.
task: tutorial
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.30, 0.36], -0.15, 0.025], color: red}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, 0.20, 0.025], color: blue}
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [0.55, -0.30, 0.02]
    color: orange
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}
plan:
  # step 2: left hands the bar to right at the middle of the table, right puts it down
  - {id: give, action: handover,
     args: [left, right, bar, [0.45, 0.0, 0.20], bar.far_end, bar.near_end]}
  - {id: put_bar, action: place, args: [right, bar, [0.45, 0.33, 0.02]], after: [give]}
  # step 3: blue onto the spot, then red on top of it, by whichever arm the optimiser picks
  - {id: base, action: pick_place, args: ['?b', blue, [0.30, 0.0, 0.025]]}
  - {id: top, action: stack, args: ['?t', red, blue]}
order:
  - give.exchange < base.approach   # right finishes the hand-over before it fetches blue
  - base.retreat < top.carry        # blue is on the spot before red is carried over it
# step 4: red is knocked out of the gripper 0.5 s after it is grasped
disturbances:
  - {kind: knock, target: red, on: grasp red, delay: 0.5}
# step 5: what must hold when the graph is done
success:
  - near(red.center, blue.center + [0, 0, 0.05], 0.015)
  - near(bar.center, [0.45, 0.33, 0.02], 0.02)
settings:
  min_agent_distance: 0.09
