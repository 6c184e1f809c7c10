name: gap_rotation
description: >
  A 10 cm x 5 cm block must pass a 7 cm gap in a wall: narrower than its long
  side, so it has to turn a quarter on the way through and back after.
bounds: [0.0, 0.0, 0.60, 0.60]
object:
  shape: rectangle
obstacles:
  - name: wall_left
    polygon: [[0.0, 0.29], [0.265, 0.29], [0.265, 0.31], [0.0, 0.31]]
  - name: wall_right
    polygon: [[0.335, 0.29], [0.60, 0.29], [0.60, 0.31], [0.335, 0.31]]
start: [0.15, 0.12, 0.0]
goal: [0.45, 0.48, 0.0]
