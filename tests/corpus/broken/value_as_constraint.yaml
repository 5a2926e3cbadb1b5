task: t
agents:
  left: {kind: ur5e}
objects:
  red: {position: [0.4, 0, 0.025]}
  blue: {position: [0.5, 0.1, 0.025]}
plan:
  - {id: tower, action: stack, args: ['?a', red, blue]}
success:
  - distance(red.center, blue.center)
