# std's one-stage handover the other way round: right gives the bar to left at the centre,
# left puts it down on its side. specs/std/handover.yaml mirrored across y = 0 except for the
# grips: the giver holds the near end (x = -0.12) and the taker the far end, as the header of
# specs/handover.yaml says a right-to-left hand-over needs (with the grips as left has them
# there every run stops at 0.95 s, both worlds, seeds 0-4: no feasible waypoints, the arms'
# bodies would overlap at the meet). It checks that the one-stage exchange does not depend on
# which arm is declared first: in PyBullet the taker (left, declared first) used to close on a
# bar still welded to the giver, which then let go of it (the bar fell at seeds 0-4).
# Closed-loop in both worlds: tests/mpc/test_std_library.py, tests/backends/test_pybullet_std.py.
task: std_handover_mirrored
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [[0.38, 0.42], [0.23, 0.27], 0.02]
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}

plan:
  - {id: give, action: handover,
     args: [right, left, bar, [0.40, 0.0, 0.20], bar.near_end, bar.far_end]}
  - {id: put_down, action: place, args: [left, bar, [0.40, -0.25, 0.02]], after: [give]}
success:
  - near(bar.center, [0.40, -0.25, 0.02], 0.02)
settings:
  min_agent_distance: 0.09
