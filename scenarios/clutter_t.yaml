name: clutter_t
description: >
  A T-shaped part threaded between scattered blocks of several shapes to a
  goal on the far side of the table.
bounds: [0.0, 0.0, 0.80, 0.80]
object:
  shape: T
obstacles:
  - name: block_a
    polygon: [[0.20, 0.15], [0.30, 0.15], [0.30, 0.30], [0.20, 0.30]]
  - name: wedge_b
    polygon: [[0.40, 0.35], [0.55, 0.30], [0.50, 0.45]]
  - name: block_c
    polygon: [[0.15, 0.45], [0.32, 0.45], [0.32, 0.52], [0.15, 0.52]]
  - name: hexagon_d
    polygon: [[0.60, 0.55], [0.65, 0.5634], [0.68, 0.61], [0.65, 0.6566], [0.60, 0.67], [0.57, 0.61]]
  - name: bar_e
    polygon: [[0.38, 0.60], [0.45, 0.60], [0.45, 0.78], [0.38, 0.78]]
start: [0.10, 0.10, 0.0]
goal: [0.65, 0.30, 3.14159]
