"""Drive the ribbon: curvature -> tendon force -> CAN frames, under a safety state machine."""
