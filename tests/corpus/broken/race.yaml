task: t
agents:
  left: {kind: ur5e}
  right: {kind: ur5e, base: [0, 1, 0]}
objects:
  red: {position: [0.4, 0.2, 0.025]}
  blue: {position: [0.5, 0.6, 0.025]}
plan:
  - {id: move_red, action: pick_place, args: ['?a', red, [0.45, 0.5, 0.025]]}
  - {id: blue_on_red, action: stack, args: ['?b', blue, red]}
