# Parameters of the planner node (ros2 run needle_planner planner --ros-args --params-file ...).
/**/planner:  # the planner in any namespace (-r __ns:=/lab1)
  ros__parameters:
    calibration_file: ""          # empty: the bundled config/calibration.yaml (example values)
    insertion_force: 0.5          # N, force to advance the needle, in the work cost
    curvature_change_cost: 0.02   # J per curvature change when choosing between paths
    twist_cost: 0.02              # J per twist when choosing between paths
    path_step: 0.0005             # m between poses of plan_path
    mode: anytime                 # the look-ahead improved within the budget; or lookahead, optimal
    anytime_budget_2d: 0.05       # s an anytime plan may improve on the look-ahead's in 2D
    anytime_budget_3d: 0.15       # s an anytime plan may improve on the look-ahead's in 3D
    replan_budget: 0.02           # s at most of improving, for a plan made during an insertion
    replan_lead: 0.001            # m: a plan made during an insertion takes over this far ahead
                                  # of the driver (>= insertion speed x status period + planning)
    driver_status_timeout: 1.0    # s: an older driver_status is not taken as the needle's state
    detour_warning_ratio: 1.5     # a plan longer than this times the waypoint polyline: WARN
    trusted_driver: /driver       # driver_status counts only while this node is its one publisher
    # Request limits (needle_planner/model/limits.py; needle-plan uses the same defaults):
    workspace_radius: 0.3         # m: every waypoint and obstacle vertex within this of the entry
    max_plan_length: 1.0          # m: a longer waypoint polyline refused, a longer plan infeasible
    max_waypoints: 100            # waypoints in one request
    max_obstacles: 100            # obstacles in one request
    max_obstacle_vertices: 100    # vertices of one obstacle
    planning_time_limit: 5.0      # s: a search still running then is stopped, the plan infeasible
