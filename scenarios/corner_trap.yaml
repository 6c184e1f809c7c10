name: corner_trap
description: >
  A 9 cm square starts wedged in the table's corner, 1 mm from both rims,
  and must go along the top rim to a goal against it. The pushes that a
  free-space controller wants (from the right, into the part) need the
  pusher between the part and the rim: none can be made, and no push it can
  make moves the part towards the goal. A trap state, unless a push along
  the rim (at a steep angle on the bottom face) slides the part out.
bounds: [0.0, 0.0, 0.40, 0.40]
object:
  shape: square
start: [0.354, 0.354, 0.0]
goal: [0.16, 0.354, 0.0]
tolerance:
  position: 0.01
  angle: 0.1
