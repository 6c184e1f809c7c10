name: blocked_corridor
description: >
  The L-shape from the left of a central block to its right. The way below
  the block is the shorter and the planner takes it; once six pushes are
  over, a plug closes that way at the block's far end, and the part must
  re-plan over the block's top, the longer way.
bounds: [0.0, 0.0, 0.70, 0.60]
object:
  shape: L
obstacles:
  - name: block
    polygon: [[0.25, 0.20], [0.45, 0.20], [0.45, 0.42], [0.25, 0.42]]
start: [0.10, 0.25, 0.0]
goal: [0.60, 0.25, 0.0]
changes:
  - after_pushes: 6
    add:
      name: plug
      polygon: [[0.41, 0.0], [0.45, 0.0], [0.45, 0.20], [0.41, 0.20]]
