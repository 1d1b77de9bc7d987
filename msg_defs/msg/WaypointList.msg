# A planning request from the surgical console: where the needle enters and the ordered
# waypoints it must pass through. SI units (m), positions in header.frame_id.
#
# Limits (the planner's parameters, defaults in brackets; over one: STATUS_INVALID_INPUT naming
# the field): at most max_waypoints [100] points, each within workspace_radius [0.3 m] of the
# entry position, which lies within 1000 m of the frame's origin; a polyline from the entry
# through the points no longer than max_plan_length [1 m]; min_radius at most 1000 m; margin
# below workspace_radius. A plan longer than max_plan_length, or not found within
# planning_time_limit [5 s], is STATUS_INFEASIBLE.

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
