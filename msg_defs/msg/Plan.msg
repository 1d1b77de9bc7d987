# The planner's answer to one WaypointList. A plan whose status is not STATUS_OK has no segments
# and a reason naming the offending waypoint, key or leg.
#
# Limits of the driver (its parameters, defaults in brackets): it arms a plan only while its
# trusted_planner [/planner] is this topic's one publisher; a plan of more than
# max_plan_segments [1000] segments, or whose serialized message exceeds 4 MiB, is refused (a
# FAULT) before it is read; one longer than max_plan_length [0.2 m] or the DBC's insertion
# range after its checks.

uint8 STATUS_OK = 0
uint8 STATUS_INVALID_INPUT = 1
uint8 STATUS_INFEASIBLE = 2

std_msgs/Header header

# Increments with every plan this planner publishes.
uint32 plan_id

uint8 status
string reason

Segment[] segments
PlanMetrics metrics

# What the plan was made for, so a consumer (the driver) can verify it on its own.
geometry_msgs/Pose entry
geometry_msgs/Point[] waypoints
Obstacle[] obstacles
float64 min_radius          # m
float64 margin              # m

# A plan made during an insertion: it repeats plan continues_plan_id (the one the driver is
# executing) up to splice_depth (m of insertion) and goes on from the pose there. 0 and 0.0 for
# a plan from the entry.
uint32 continues_plan_id
float64 splice_depth
# Where (m of insertion) the plan's first segment starts. 0.0, except for a plan from a measured
# tip pose (the closed loop's): its entry is the tip as estimated and predicted to splice_depth,
# its waypoints the ones not yet passed, and its segments start there (start_depth equals
# splice_depth); the driver takes it over at that depth without repeating anything.
float64 start_depth

# What made it: the calibration (a hash of the fitted values, "sha256:" and 16 hex digits, and
# the first line of the calibration's source) and the planner's software version. A driver
# whose calibration has another identity refuses the plan.
string calibration_id
string calibration_source
string software_version
