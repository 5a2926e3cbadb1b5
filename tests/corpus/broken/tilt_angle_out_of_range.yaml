task: t
agents:
  left: {kind: ur5e}
objects:
  red: {position: [0.4, 0, 0.025]}
plan:
  - {id: move, action: pick_place, args: ['?a', red, [0.5, 0.1, 0.025]]}
success:
  - tilt(red.center, 4.0)
