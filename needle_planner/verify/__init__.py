"""Independent checks of a plan, used before the planner publishes and before the driver executes
(plan_checks), with a clearance measured by code of its own (clearance)."""

from needle_planner.verify.clearance import METRIC_TOLERANCE, plan_clearance
from needle_planner.verify.nearest import closest_arc_length
from needle_planner.verify.plan_checks import (
    ANGLE_TOLERANCE,
    POSITION_TOLERANCE,
    VerificationError,
    passage_depths,
    verify_plan,
)

__all__ = [
    "ANGLE_TOLERANCE",
    "METRIC_TOLERANCE",
    "POSITION_TOLERANCE",
    "VerificationError",
    "closest_arc_length",
    "passage_depths",
    "plan_clearance",
    "verify_plan",
]
