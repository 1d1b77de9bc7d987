# A planning request from the surgical console: where the needle enters and the ordered
# waypoints it must pass through. SI units (m), positions in header.frame_id.

std_msgs/Header header

# Entry pose of the needle tip. The orientation's x axis is the insertion direction, its y axis
# the side the ribbon bends toward for positive curvature (tip frame, ARCHITECTURE.md).
geometry_msgs/Pose entry

# Ordered waypoints; the planned path passes through each one exactly.
geometry_msgs/Point[] points

# Minimum bending radius of the needle in use (m, > 0).
float64 min_radius

# Required clearance between the needle path and every obstacle (m, >= 0).
float64 margin
