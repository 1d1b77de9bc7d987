"""The three-waypoint look-ahead (seed II.D) and the end path (seed II.E/F), exact.

At each waypoint P, reached from the current pose, the exit heading should point at the next
waypoint Q so that the next leg can start straight. The headings reachable at P with one arc and
one line (the tangent join, MP V) form a cone (primitives.families.reachable_headings): seen
from the pose, turning toward P's side,

- arc then line, |k| from the single arc's 2 sin(alpha)/d (MP III) up to the tightest allowed
  curvature (the modified MP II), and
- line then arc, |k| from the same single arc up to the tightest curvature (P ahead only).

The two families meet at the single arc, so the cone is one interval of headings, or two when the
calibration forbids the smallest curvatures. The candidates are the seed's: the tangent join that
aims exactly at Q when its heading lies inside the cone, and the cone's boundaries (the tightest
arc + line, the single arc, the line + tightest arc). The seed takes the aimed leg, else the
nearer boundary; here the work heuristic decides between them, over this leg plus a closed-form
estimate of the next. That gives the seed's choice in ordinary cases and refuses its detours:
for a point nearly behind the pose, the "reachable" aimed heading or the single-arc boundary can
be an arc of metres. A point inside the tightest turning circle on its side has no cone: the tip
turns away and back (two arcs).

The last leg has no next waypoint: its free radius minimises the work (seed eqs. 2-6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import minimize_scalar

from needle_planner.geometry.frames import TAU, Pose2D
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.primitives.closed_form import (
    arc_line_to_point,
    arc_to_point,
    tangent_join,
    turn_away_and_back,
)
from needle_planner.primitives.families import ARC_THEN_LINE, reachable_headings
from needle_planner.primitives.legs import EPS, Leg, NoSolution
from needle_planner.search.context import PlanningContext


@dataclass(frozen=True)
class ExitChoice:
    """The leg to a waypoint and why its exit heading was chosen."""

    leg: Leg
    kind: str  # "toward_next", "cone_boundary", "turn_away_and_back", "end_path"


def _turn_away_and_back(
    pose: Pose2D, point: tuple[float, float], bounds: CurvatureBounds
) -> ExitChoice | NoSolution:
    if bounds.arc_min > bounds.arc_max:
        return NoSolution(
            "it is off the tangent line and no arc is allowed: the calibrated curvature range "
            f"starts at {bounds.arc_min:.6g} 1/m, above the needle's {bounds.arc_max:.6g} 1/m"
        )
    leg = turn_away_and_back(pose, point, bounds.arc_max)
    if isinstance(leg, NoSolution):
        return NoSolution(f"no arc within the curvature bounds reaches it ({leg.reason})")
    return ExitChoice(leg, "turn_away_and_back")


def choose_exit(
    context: PlanningContext,
    pose: Pose2D,
    point: tuple[float, float],
    next_point: tuple[float, float],
    previous_curvature: float | None = None,
) -> ExitChoice | NoSolution:
    """The leg from `pose` to `point` whose exit heading looks ahead to `next_point`."""
    bounds = context.bounds
    toward = math.atan2(next_point[1] - point[1], next_point[0] - point[0])
    cone = reachable_headings(pose, point, bounds)
    if not cone:
        return _turn_away_and_back(pose, point, bounds)

    def cost(choice: ExitChoice) -> float:
        return window_cost(context, choice.leg, next_point, previous_curvature)

    candidates = [
        ExitChoice(interval.boundary_leg(pose, point, low), "cone_boundary")
        for interval in cone
        for low in (True, False)
    ]
    for side in sorted({interval.side for interval in cone}):
        turn = (side * (toward - pose.heading)) % TAU
        if any(i.side == side and i.contains(turn) for i in cone):
            leg = tangent_join(pose, point, toward, bounds, side)
            if isinstance(leg, Leg):
                candidates.insert(0, ExitChoice(leg, "toward_next"))
    return min(candidates, key=cost)


def window_cost(
    context: PlanningContext,
    leg: Leg,
    next_point: tuple[float, float] | None,
    previous_curvature: float | None = None,
) -> float:
    """Cost of a leg plus a closed-form estimate of the next one to `next_point` (none for the
    last leg): the cheaper end of its arc + line family (the single arc, the tightest arc +
    line), or turning away and back."""
    bounds, objective = context.bounds, context.objective
    own = objective.pieces_cost(list(leg.pieces), previous_curvature)
    if next_point is None:
        return own
    end = leg.end
    last = leg.pieces[-1][0] if leg.pieces else previous_curvature
    afters = [
        after
        for after in (
            arc_to_point(end, next_point, bounds),
            arc_line_to_point(end, next_point, bounds.arc_max),
        )
        if isinstance(after, Leg)
    ]
    if not afters:
        after = turn_away_and_back(end, next_point, bounds.arc_max)
        if isinstance(after, NoSolution):
            return math.inf
        afters = [after]
    return own + min(objective.pieces_cost(list(after.pieces), last) for after in afters)


def end_path(
    context: PlanningContext,
    pose: Pose2D,
    point: tuple[float, float],
    previous_curvature: float | None = None,
) -> ExitChoice | NoSolution:
    """The last leg: arc then line to `point`, the curvature minimising work plus changes.

    The family runs from the single arc (MP III) to the tightest arc + line (modified MP II);
    scipy's bounded Brent search finds the interior minimum, compared against both ends.
    """
    bounds = context.bounds
    families = [i for i in reachable_headings(pose, point, bounds) if i.family is ARC_THEN_LINE]
    if not families:
        return _turn_away_and_back(pose, point, bounds)

    def cost(leg: Leg) -> float:
        return context.objective.pieces_cost(list(leg.pieces), previous_curvature)

    candidates = []
    for interval in families:
        low, high = interval.curvature_high, interval.curvature_low  # widest .. tightest
        low, high = min(low, high), max(low, high)

        def leg_at(k: float, side: int = interval.side) -> Leg:
            leg = arc_line_to_point(pose, point, k, side)
            if not isinstance(leg, Leg):
                raise ArithmeticError(f"the end path's family has no leg at {k} 1/m: "
                                      f"{leg.reason}")
            return leg

        candidates += [leg_at(low), leg_at(high)]
        if high - low > EPS * high:
            found = minimize_scalar(
                lambda k, leg_at=leg_at: cost(leg_at(k)),
                bounds=(low, high),
                method="bounded",
                options={"xatol": 1e-9 * high},
            )
            candidates.append(leg_at(float(found.x)))
    return ExitChoice(min(candidates, key=cost), "end_path")
