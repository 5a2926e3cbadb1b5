# Two pours in turn into one bowl: left pours its cup (std `pour`) and sets it back, right
# pours its cup into the same bowl once left's cup is upright again
# (`order: pour_l.upright < pour_r.over`), then sets it back. Both arms need `dof: pose`.
# Only one cup may start with liquid (docs; validate refuses a second `liquid:` with
# "'cup_r' and 'cup_l' both start with liquid; the simulation pours from one cup"), so
# right's pour is judged only geometrically; left's 30 particles must reach the bowl.
# Written from the docs only (trial session). Validate: passed at the 1st attempt.
# Results: kinematic seeds 0-4 all success (done 14.3-15.3 s); PyBullet seeds 0-2 all success
# (14.2-14.6 s). Workarounds: none. Noticed: every run logs 9-17 `solver_failure` events
# "waypoint problem: no feasible assignment" in the ~0.7 s after each `upright`, though the
# plan has no assignable subtask; a successful run does not report how many particles
# reached the bowl (only a failure does: "only 0/30 particles (0%) ended in cup_r ...").
task: two_pours
description: Left pours its cup into the bowl, then right pours its cup into the same bowl.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], dof: pose, start: [0.30, 0.35, 0.30]}

objects:
  cup_l:
    shape: cup
    size: [0.035, 0.10]
    position: [[0.36, 0.42], [-0.30, -0.24], 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
    liquid: {particles: 30, into: bowl}
    color: orange
  cup_r:
    shape: cup
    size: [0.035, 0.10]
    position: [[0.36, 0.42], [0.24, 0.30], 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
    color: yellow
  bowl:
    shape: cup
    size: [0.045, 0.10]
    position: [0.36, 0.0, 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
    color: white

plan:
  - {id: pour_l, action: pour, args: [left, cup_l, bowl]}
  - {id: back_l, action: place, args: [left, cup_l, [0.38, -0.27, 0.05]], after: [pour_l]}
  - {id: pour_r, action: pour, args: [right, cup_r, bowl]}
  - {id: back_r, action: place, args: [right, cup_r, [0.38, 0.27, 0.05]], after: [pour_r]}

order:
  - pour_l.upright < pour_r.over

success:
  - near(cup_l.base, [0.38, -0.27, 0.0], 0.02)
  - near(cup_r.base, [0.38, 0.27, 0.0], 0.02)
  - near(bowl.base, [0.36, 0.0, 0.0], 0.02)
