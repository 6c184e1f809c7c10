name: l_shape_free_a
description: >
  The paper's first free-table task: the L-shaped part pushed from
  (0.40, 0.40, 0.8) to the origin, no obstacles.
bounds: [-0.20, -0.20, 0.60, 0.60]
object:
  shape: L
  height: 0.03
  mass: 0.2
start: [0.40, 0.40, 0.8]
goal: [0.0, 0.0, 0.0]
tolerance:
  position: 0.01
  angle: 0.1
