"""The plan cost: the work heuristic of seed eq. 6, generalised to the calibrated force model,
plus a cost per curvature change and per twist. The one place it is written; every search, the
plan metrics and the benchmarks read it from here.

    work = insertion_force * total_length + sum(length_i * tendon_force(curvature_i))  (J = N m)
    cost = work + curvature_change * (curvature changes) + twist * (twists)            (J)

A curvature change is a pair of adjacent pieces with different curvatures (across a twisted
joint too); a twist is a leg or segment that starts with a non-zero twist. Pieces are
(curvature 1/m, length m) pairs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from needle_planner.model.force_model import ForceModel

# The largest weight of the cost (N or J): far above any sensible choice, and small enough that
# no plan's cost overflows.
MOST_WEIGHT = 100.0


@dataclass(frozen=True)
class CostWeights:
    """insertion_force: N to advance the needle; curvature_change and twist: J per event."""

    insertion_force: float = 0.5
    curvature_change: float = 0.02
    twist: float = 0.02


def curvature_changes(curvatures: Sequence[float]) -> int:
    """Adjacent pieces whose curvatures differ."""
    return sum(1 for a, b in zip(curvatures, curvatures[1:], strict=False) if a != b)


@dataclass(frozen=True)
class Objective:
    """The cost of pieces, legs and plans under one force model and one set of weights."""

    model: ForceModel
    weights: CostWeights = field(default_factory=CostWeights)

    def work(self, pieces: Iterable[tuple[float, float]]) -> float:
        """Work (J) to insert the pieces: seed eq. 6 summed over them."""
        total = 0.0
        force = self.weights.insertion_force
        for curvature, length in pieces:
            total += length * (force + self.model.tendon_force(curvature))
        return total

    def pieces_cost(self, pieces: Sequence[tuple[float, float]],
                    previous_curvature: float | None = None) -> float:
        """Work plus the curvature-change penalty (J), counting a change from
        `previous_curvature` (the piece before them; None: nothing before)."""
        curvatures = [k for k, _ in pieces]
        if previous_curvature is not None:
            curvatures.insert(0, previous_curvature)
        return self.work(pieces) + self.weights.curvature_change * curvature_changes(curvatures)

    def leg_cost(self, twist: float, pieces: Sequence[tuple[float, float]],
                 previous_curvature: float | None = None) -> float:
        """pieces_cost of a leg that starts with `twist` (rad), plus the twist penalty."""
        return self.pieces_cost(pieces, previous_curvature) + self.twist_cost(twist)

    def twist_cost(self, twist: float) -> float:
        """The penalty (J) of a leg or segment starting with `twist` (rad): 0 for none."""
        return self.weights.twist * (twist != 0.0)

    def chain_cost(self, legs, previous_curvature: float | None = None) -> float:
        """The cost of consecutive (twist, pieces) legs, the first after a piece of
        `previous_curvature`: every curvature change counted, twisted joints included."""
        total = 0.0
        for twist, pieces in legs:
            total += self.pieces_cost(list(pieces), previous_curvature)
            total += self.twist_cost(twist)
            previous_curvature = pieces[-1][0]
        return total

    def segments_cost(self, segments) -> float:
        """The cost of a plan's segments (model.plan.Segment): what its metrics count."""
        cost = self.pieces_cost([(s.curvature, s.length) for s in segments])
        return cost + self.weights.twist * sum(1 for s in segments if s.twist != 0.0)

    # Straight-line estimates: corner routes around obstacles, before any arc is built.
    @property
    def corner_cost(self) -> float:
        """A route's corner is rounded by an arc between two lines: two curvature changes."""
        return 2.0 * self.weights.curvature_change

    def line_cost(self, length: float) -> float:
        """Insertion work (J) of `length` (m) with no tendon force."""
        return self.weights.insertion_force * length

    def route_cost(self, length: float, corners: int) -> float:
        """A corner route's estimate: its polyline `length` (m) and `corners`."""
        return self.weights.insertion_force * length + self.corner_cost * corners

    # Vectorised forms (numpy arrays of legs) for optimal mode's grids.
    def arc_work(self, curvature, length, bounds):
        """Tendon-force work (J) of arcs of |curvature| and length (arrays); inf where the
        curvature is outside `bounds` (a model.bounds.CurvatureBounds) or not a number."""
        k = np.nan_to_num(np.abs(curvature), nan=np.inf)
        slack = 1e-12 * bounds.arc_max
        inside = (k >= bounds.arc_min - slack) & (k <= bounds.arc_max + slack)
        force = self.model.forces(np.where(inside, k, bounds.arc_max))
        return np.where(inside, length * force, np.inf)

    def grid_cost(self, arc_length, line_length, arc_work, changes):
        """pieces_cost of legs given as arrays: arc and line lengths (m), the arcs' tendon-force
        work (J) and the curvature changes within each leg."""
        return (self.weights.insertion_force * (arc_length + line_length) + arc_work
                + self.weights.curvature_change * changes)
