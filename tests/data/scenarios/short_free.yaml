name: short_free
description: >
  A short hop on the free table for the report's test data
  (tests/data/make_results_small.py): the L-shaped part pushed 8 cm and
  turned a little, so an episode ends in a few simulated seconds.
bounds: [-0.10, -0.10, 0.40, 0.30]
object:
  shape: L
  height: 0.03
  mass: 0.2
start: [0.05, 0.10, 0.0]
goal: [0.13, 0.10, 0.2]
tolerance:
  position: 0.02
  angle: 0.2
