name: gap_turn
description: >
  A 10 cm x 5 cm block lies lengthwise in a 9 cm corridor below a wall and
  must go up through a 7 cm gap in the wall. It is too long to turn in the
  corridor (its diagonal is 11.2 cm) and too long to pass the gap lengthwise:
  it has to turn with one end in the gap, against the gap's edge.
bounds: [0.0, 0.0, 0.50, 0.50]
object:
  shape: rectangle
obstacles:
  - name: floor_bar
    polygon: [[0.0, 0.14], [0.50, 0.14], [0.50, 0.16], [0.0, 0.16]]
  - name: wall_left
    polygon: [[0.0, 0.25], [0.215, 0.25], [0.215, 0.27], [0.0, 0.27]]
  - name: wall_right
    polygon: [[0.285, 0.25], [0.50, 0.25], [0.50, 0.27], [0.285, 0.27]]
start: [0.10, 0.205, 0.0]
goal: [0.25, 0.36, 1.5708]
