task: t
agents:
  left: {kind: ur5e}
objects:
  red: {position: [0.4, 0, 0.025]}
plan:
  - {id: move, action: pick, args: [robot3, red]}
