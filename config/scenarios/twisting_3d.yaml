# A 3D path that leaves the entry's plane at every waypoint, around two polyhedra: each leg
# twists the ribbon into a new bending plane.
needle:
  min_radius: 0.03
entry:
  position: [0.0, 0.0, 0.0]
  direction: [1.0, 0.0, 0.0]
waypoints:
  - [0.030, 0.004, 0.006]
  - [0.060, 0.000, 0.012]
  - [0.090, -0.006, 0.010]
  - [0.130, -0.006, 0.002]
obstacles:
  - vertices: [[0.0435, 0.0005, 0.0075], [0.0465, 0.0005, 0.0075], [0.0435, 0.0035, 0.0075],
               [0.0465, 0.0035, 0.0075], [0.0435, 0.0005, 0.0105], [0.0465, 0.0005, 0.0105],
               [0.0435, 0.0035, 0.0105], [0.0465, 0.0035, 0.0105]]
  - vertices: [[0.100, -0.008, 0.003], [0.104, -0.004, 0.004], [0.101, -0.003, 0.008],
               [0.103, -0.008, 0.007]]
margin: 0.001
