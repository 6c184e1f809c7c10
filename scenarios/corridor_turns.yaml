name: corridor_turns
description: >
  The L-shape through a corridor with four turns: up the left lane, over the
  first wall, down the middle, under the second wall and up to the goal.
bounds: [0.0, 0.0, 0.90, 0.60]
object:
  shape: L
obstacles:
  - name: wall_1
    polygon: [[0.25, 0.0], [0.29, 0.0], [0.29, 0.42], [0.25, 0.42]]
  - name: wall_2
    polygon: [[0.55, 0.18], [0.59, 0.18], [0.59, 0.60], [0.55, 0.60]]
start: [0.12, 0.12, 0.0]
goal: [0.75, 0.48, 0.0]
