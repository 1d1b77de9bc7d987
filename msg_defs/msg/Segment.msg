# One constant-curvature segment of a plan (tip frame conventions of ARCHITECTURE.md).

# Pose at the segment start, after the twist has been applied.
geometry_msgs/Pose start

# Signed curvature (1/m): positive bends toward the tip frame's +y axis; 0 is a straight line.
float64 curvature

# Arc length (m, > 0).
float64 length

# Rotation of the ribbon about its tangent at the segment start (rad).
float64 twist
