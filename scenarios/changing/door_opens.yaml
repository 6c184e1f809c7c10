name: door_opens
description: >
  A T-shaped part pushed east through a wall across the table. A door
  closes the wall's gap, so the planner first takes the long way round the
  wall's north end; at 4 s of simulated time the door is taken away, and
  the part re-plans through the gap, the shorter way.
bounds: [0.0, 0.0, 0.70, 0.60]
object:
  shape: T
obstacles:
  - name: wall_south
    polygon: [[0.33, 0.0], [0.37, 0.0], [0.37, 0.20], [0.33, 0.20]]
  - name: door
    polygon: [[0.33, 0.20], [0.37, 0.20], [0.37, 0.36], [0.33, 0.36]]
  - name: wall_north
    polygon: [[0.33, 0.36], [0.37, 0.36], [0.37, 0.44], [0.33, 0.44]]
start: [0.12, 0.26, 0.0]
goal: [0.58, 0.26, 0.0]
changes:
  - at: 4.0
    remove: door
