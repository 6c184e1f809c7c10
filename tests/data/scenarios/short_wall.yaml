name: short_wall
description: >
  The last 8 cm of wall_slide for the report's test data
  (tests/data/make_results_small.py): slide the block along the wall into
  the corner with the end stop, with a looser tolerance, so an episode ends
  in a few simulated seconds.
bounds: [0.0, 0.0, 0.50, 0.40]
object:
  shape: rectangle
obstacles:
  - name: wall
    polygon: [[0.02, 0.30], [0.45, 0.30], [0.45, 0.32], [0.02, 0.32]]
  - name: end_stop
    polygon: [[0.43, 0.20], [0.45, 0.20], [0.45, 0.30], [0.43, 0.30]]
start: [0.30, 0.274, 0.0]
goal: [0.379, 0.274, 0.0]
tolerance:
  position: 0.015
  angle: 0.1
