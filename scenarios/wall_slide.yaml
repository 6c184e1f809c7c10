name: wall_slide
description: >
  Slide a 10 cm x 5 cm block along a wall into the corner the wall makes
  with an end stop. It starts against the wall and its goal touches both
  (1 mm off each): the goal's own grid cell is blocked, and the last
  centimetres are pushing in contact. With 1 cm sensing error, only the wall
  and the stop can place the block within the 6 mm tolerance.
bounds: [0.0, 0.0, 0.50, 0.40]
object:
  shape: rectangle
obstacles:
  - name: wall
    polygon: [[0.02, 0.30], [0.45, 0.30], [0.45, 0.32], [0.02, 0.32]]
  - name: end_stop
    polygon: [[0.43, 0.20], [0.45, 0.20], [0.45, 0.30], [0.43, 0.30]]
start: [0.10, 0.274, 0.0]
goal: [0.379, 0.274, 0.0]
tolerance:
  position: 0.006
  angle: 0.05
