"""The curvatures a plan may use: the needle's bending limit and the calibrated range together."""

from __future__ import annotations

from dataclasses import dataclass

from needle_planner.model.force_model import ForceModel
from needle_planner.model.plan import PlanRequest


@dataclass(frozen=True)
class CurvatureBounds:
    """Curvatures an arc may have: arc_min <= |k| <= arc_max (1/m); k = 0 (a line) always."""

    arc_min: float
    arc_max: float

    def allows(self, curvature: float) -> bool:
        k = abs(curvature)
        slack = 1e-12 * self.arc_max
        return k == 0.0 or self.arc_min - slack <= k <= self.arc_max + slack


def curvature_bounds(request: PlanRequest, model: ForceModel) -> CurvatureBounds:
    """The needle's 1/min_radius and the calibrated curvature range together (1/m)."""
    return CurvatureBounds(model.curvature_min, min(1.0 / request.min_radius, model.curvature_max))
