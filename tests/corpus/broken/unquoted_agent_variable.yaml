task: unquoted
agents:
  a: {kind: point}
objects:
  red: {position: [0.4, 0.0, 0.025]}
plan:
  - {id: s, action: pick, args: [?a, red]}
