task: t
agents:
  left: {kind: ur5e}
objects:
  table_spot: {position: [0.4, 0, 0.0], fixed: true}
plan:
  - {id: move, action: pick, args: ['?a', table_spot]}
