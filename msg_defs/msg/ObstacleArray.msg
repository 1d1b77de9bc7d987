# Every obstacle the planner must avoid, in header.frame_id. Published transient-local: the latest
# array replaces the previous one.
std_msgs/Header header
Obstacle[] obstacles
