name: peg_in_hole
description: >
  Peg-in-hole by pushing (the paper's Figure 7): a 25 mm x 80 mm peg pushed
  into a 31 mm slot, 3 mm of clearance each side, its far end 5 mm short of
  the slot's bottom. The block is one non-convex polygon.
bounds: [0.0, 0.0, 0.50, 0.50]
object:
  shape: peg
obstacles:
  - name: slotted_block
    polygon: [[0.10, 0.35], [0.2345, 0.35], [0.2345, 0.43], [0.2655, 0.43],
              [0.2655, 0.35], [0.40, 0.35], [0.40, 0.45], [0.10, 0.45]]
start: [0.12, 0.12, 1.2]
goal: [0.25, 0.385, 0.0]
tolerance:
  position: 0.003
  angle: 0.03
