name: no_path
description: >
  The goal lies in a walled pocket with no opening: there is no
  collision-free path, and the planner must say so quickly.
bounds: [0.0, 0.0, 0.70, 0.70]
object:
  shape: L
obstacles:
  - name: pocket_south
    polygon: [[0.28, 0.28], [0.52, 0.28], [0.52, 0.30], [0.28, 0.30]]
  - name: pocket_north
    polygon: [[0.28, 0.50], [0.52, 0.50], [0.52, 0.52], [0.28, 0.52]]
  - name: pocket_west
    polygon: [[0.28, 0.30], [0.30, 0.30], [0.30, 0.50], [0.28, 0.50]]
  - name: pocket_east
    polygon: [[0.50, 0.30], [0.52, 0.30], [0.52, 0.50], [0.50, 0.50]]
start: [0.12, 0.12, 0.0]
goal: [0.40, 0.40, 0.0]
