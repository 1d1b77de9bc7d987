# Obstacles across the straight chords: the plan must round them with 1 mm clearance.
needle:
  min_radius: 0.03
entry:
  position: [0.0, 0.0]
  direction: [1.0, 0.0]
waypoints:
  - [0.050, 0.004]
  - [0.095, 0.012]
  - [0.135, 0.004]
obstacles:
  - vertices: [[0.026, -0.003], [0.031, -0.003], [0.031, 0.001], [0.026, 0.001]]
  - vertices: [[0.070, 0.006], [0.075, 0.007], [0.074, 0.011], [0.071, 0.010]]
  - vertices: [[0.112, 0.007], [0.118, 0.007], [0.116, 0.011]]
margin: 0.001
