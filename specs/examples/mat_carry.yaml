# Two arms carry one long flexible mat (a 40 x 10 cm strip, `shape: cloth`) by its ends,
# synchronised at every stage: grasp both ends together, lift them level, carry the mat
# 15 cm further out keeping it taut (ends >= 28 cm apart) and level (ends within 3 cm in
# height), lay it down, let go together. Written from the docs only (trial 15).
# Why a cloth: a rigid beam grasped at both ends by two arms is refused by validate (two
# agents cannot carry one rigid object); a cloth's keypoints move independently
# (spec-language.md, Objects), as std's `fold` uses. Its first runs stopped on a NaN from
# the `distance` relation where both ends were guessed at one point (fixed in session 15).
task: mat_carry
description: Two arms lift a 40 cm mat by its ends together, carry it taut and level, and lay it 15 cm further out.

agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}

objects:
  mat:
    shape: cloth
    size: [0.10, 0.40]
    position: [[0.38, 0.42], [-0.02, 0.02], 0.002]
    color: teal
    keypoints: {center: [0, 0, 0], end_l: [0, -0.18, 0], end_r: [0, 0.18, 0]}

actions:
  - name: co_carry
    doc: ?a and ?b grasp keypoints p and q together, lift them to `up`, carry them taut and level, and lay them at p_to and q_to.
    params: ['?a: agent', '?b: agent', 'p: keypoint', 'q: keypoint', 'p_to: vector', 'q_to: vector',
             'up: number = 0.15', 'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?a', '?b']
        waypoint: ['offset(?a.ee, p, [0, 0, clearance])', 'offset(?b.ee, q, [0, 0, clearance])']
      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, p)', 'at(?b.ee, q)']
        grasp: ['?a: p', '?b: q']
      - name: lift
        agents: ['?a', '?b']
        path: ['holding(?a, p)', 'holding(?b, q)']
        waypoint: ['offset(p, p_to, [0, 0, up])', 'offset(q, q_to, [0, 0, up])']
      - name: lay
        agents: ['?a', '?b']
        path: ['holding(?a, p)', 'holding(?b, q)', 'distance(p, q) >= 0.28', 'abs(height(p) - height(q)) <= 0.03']
        waypoint: ['offset(p, p_to, [0, 0, 0.01], 0.01)', 'offset(q, q_to, [0, 0, 0.01], 0.01)']
        dwell: 0.3
        release: ['?a: p', '?b: q']
      - name: retreat
        agents: ['?a', '?b']
        waypoint: ['offset(?a.ee, p, [0, 0, clearance])', 'offset(?b.ee, q, [0, 0, clearance])']

plan:
  - {id: carry, action: co_carry, args: ['?a', '?b', mat.end_l, mat.end_r, [0.55, -0.18, 0.002], [0.55, 0.18, 0.002]]}

success:
  - near(mat.end_l, [0.55, -0.18, 0.002], 0.04)
  - near(mat.end_r, [0.55, 0.18, 0.002], 0.04)
  - distance(mat.end_l, mat.end_r) >= 0.30
