# Bending both ways: the waypoints weave left and right of the insertion axis.
needle:
  min_radius: 0.03
entry:
  position: [0.0, 0.0]
  direction: [1.0, 0.0]
waypoints:
  - [0.025, 0.003]
  - [0.055, -0.002]
  - [0.085, 0.002]
  - [0.110, -0.001]
