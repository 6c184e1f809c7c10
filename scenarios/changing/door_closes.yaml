name: door_closes
description: >
  A 10 cm x 5 cm block pushed up through a wall across the table. The wall
  has two gaps: one right above the start, and one at the far (east) end.
  The planner takes the near gap; once four pushes are over, a sliding door
  parked on the wall's top moves 14 cm west over the near gap and closes
  it, and the part must go round by the far gap.
bounds: [0.0, 0.0, 0.60, 0.70]
object:
  shape: rectangle
obstacles:
  - name: wall_west
    polygon: [[0.0, 0.33], [0.06, 0.33], [0.06, 0.37], [0.0, 0.37]]
  - name: wall_middle
    polygon: [[0.20, 0.33], [0.44, 0.33], [0.44, 0.37], [0.20, 0.37]]
  - name: door
    polygon: [[0.20, 0.37], [0.34, 0.37], [0.34, 0.40], [0.20, 0.40]]
start: [0.13, 0.12, 0.0]
goal: [0.13, 0.58, 0.0]
changes:
  - after_pushes: 4
    move: door
    by: [-0.14, 0.0, 0.0]
