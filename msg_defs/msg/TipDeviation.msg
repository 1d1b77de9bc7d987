# The closed loop's view of an insertion: the tip as estimated from the tracked tip_pose and the
# commanded motion, against the executing plan at the depth reached (planner -> console).

std_msgs/Header header          # stamp: the latest tip pose used; frame_id: the plan's frame
uint32 plan_id                  # the executing plan (0: none followed)
float64 depth                   # m of insertion of the estimate
float64 position                # m, from the estimated tip to the plan's point at that depth
float64 heading                 # rad, between the estimated and the planned tangent
uint32 waypoints_passed         # how many waypoints the estimated tip has passed
geometry_msgs/Pose estimated_tip
geometry_msgs/Pose planned_tip
float64 tracking_age            # s since the latest tip pose (its stamp)
