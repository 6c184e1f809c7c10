name: l_shape_free_b
description: >
  The paper's second free-table task: the L-shaped part from
  (0.40, 0.40, 1.57), a quarter turn away, to the origin.
bounds: [-0.20, -0.20, 0.60, 0.60]
object:
  shape: L
start: [0.40, 0.40, 1.57]
goal: [0.0, 0.0, 0.0]
