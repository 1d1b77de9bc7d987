"""What every step of a search needs, bundled once per request (OMPL's SpaceInformation)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

from needle_planner.collision.checker import PlanarChecker, SpatialChecker
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.model.objective import Objective


@dataclass(frozen=True)
class PlanningContext:
    """The curvature bounds (1/m), the objective (the plan cost) and the collision checker:
    a PlanarChecker in the plane being searched (a 2D request's, or a 3D leg's bending plane),
    a SpatialChecker for a 3D request as a whole; how long an anytime search may improve on
    the look-ahead's plan once that is found (s; inf: to the end), and when the search must
    stop (time.perf_counter() seconds): the request's planning time limit, and once `improving`
    starts the clock, the budget from then if that comes first; the longest plan the request
    allows from where the search starts (m)."""

    bounds: CurvatureBounds
    objective: Objective
    checker: PlanarChecker | SpatialChecker
    budget: float = math.inf
    deadline: float = math.inf
    max_length: float = math.inf

    def improving(self) -> PlanningContext:
        """The context of the improvement that starts now: its deadline the budget from now, or
        the planning time limit's if that comes first."""
        return replace(self, deadline=min(self.deadline, time.perf_counter() + self.budget))

    def out_of_time(self) -> bool:
        return time.perf_counter() > self.deadline

    def in_plane(self, checker: PlanarChecker) -> PlanningContext:
        """The same context searching one plane, with that plane's checker."""
        return replace(self, checker=checker)
