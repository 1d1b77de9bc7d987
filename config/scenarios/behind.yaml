# A waypoint behind the entry direction: the needle has to turn back on itself.
needle:
  min_radius: 0.025
entry:
  position: [0.0, 0.0]
  direction: [1.0, 0.0]
waypoints:
  - [0.030, 0.020]
  - [0.010, 0.050]
  - [-0.015, 0.045]
