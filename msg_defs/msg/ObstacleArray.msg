# Every obstacle the planner must avoid, in header.frame_id. Published transient-local: the latest
# array replaces the previous one.
#
# Limits (the planner's parameters, defaults in brackets; over one, the request planned with
# these obstacles is STATUS_INVALID_INPUT naming the field): at most max_obstacles [100]
# obstacles of at most max_obstacle_vertices [100] vertices, each vertex within
# workspace_radius [0.3 m] of the request's entry.
std_msgs/Header header
Obstacle[] obstacles
