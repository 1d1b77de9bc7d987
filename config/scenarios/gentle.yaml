# A gentle sequence: every waypoint a little off the current heading.
needle:
  min_radius: 0.03
entry:
  position: [0.0, 0.0]
  direction: [1.0, 0.0]
waypoints:
  - [0.020, 0.003]
  - [0.040, 0.008]
  - [0.060, 0.010]
  - [0.080, 0.009]
