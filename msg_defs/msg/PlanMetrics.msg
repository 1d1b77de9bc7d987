# Summary figures of a plan, SI units.
float64 length              # total path length (m)
uint32 curvature_changes    # adjacent segments with different curvature
uint32 twists               # segments with non-zero twist
float64 work                # J: insertion force * length + sum(length_i * tendon_force(k_i))
float64 max_curvature       # max |curvature| over the segments (1/m)
float64 min_clearance       # smallest distance to an obstacle (m); NaN when there are none
float64 polyline_ratio      # length over the waypoint polyline (entry, then every waypoint)
float64 planning_time       # wall time spent planning (s)
