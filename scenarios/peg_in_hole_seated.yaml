name: peg_in_hole_seated
description: >
  Peg-in-hole by pushing, all the way in (the paper's Figure 7): the
  25 mm x 80 mm peg of peg_in_hole pushed into the 31 mm slot (3 mm of
  clearance each side) until it sits on the slot's bottom; the goal is 1 mm
  off the bottom, in a cell the planner's grid counts as blocked. The slot's
  walls and bottom, not the 1 cm sensing, put the peg within tolerance.
bounds: [0.0, 0.0, 0.50, 0.50]
object:
  shape: peg
obstacles:
  - name: slotted_block
    polygon: [[0.10, 0.35], [0.2345, 0.35], [0.2345, 0.43], [0.2655, 0.43],
              [0.2655, 0.35], [0.40, 0.35], [0.40, 0.45], [0.10, 0.45]]
start: [0.12, 0.12, 1.2]
goal: [0.25, 0.389, 0.0]
tolerance:
  position: 0.004
  angle: 0.05
