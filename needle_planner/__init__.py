"""Planning for a tendon-driven ribbon needle: constant-curvature plans through waypoints."""
