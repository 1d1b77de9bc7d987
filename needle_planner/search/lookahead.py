"""The three-waypoint look-ahead (seed II.D) and the end path (seed II.E/F), exact.

At each waypoint P, reached from the current pose, the exit heading should point at the next
waypoint Q so that the next leg can start straight. The headings reachable at P with one arc and
one line (the tangent join, MP V) form a cone: seen from the pose, turning toward P's side,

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
from needle_planner.model.force_model import ForceModel
from needle_planner.model.objective import CostWeights, pieces_cost
from needle_planner.model.plan import CurvatureBounds
from needle_planner.primitives.closed_form import (
    EPS,
    Leg,
    NoSolution,
    arc_line_to_point,
    arc_line_turn,
    arc_to_point,
    chord_curvature,
    line_arc_to_point,
    tangent_join,
    turn_away_and_back,
)

ARC_LINE = "arc_line"
LINE_ARC = "line_arc"


@dataclass(frozen=True)
class HeadingInterval:
    """Exit headings reachable at a point by one family of tangent joins.

    Headings are heading changes from the pose (rad, turning toward `side`: +1 left, -1 right),
    from `turn_low` to `turn_high`, reached with |curvature| `curvature_low` and
    `curvature_high` (1/m) respectively.
    """

    side: int
    family: str
    turn_low: float
    turn_high: float
    curvature_low: float
    curvature_high: float

    def contains(self, turn: float) -> bool:
        slack = EPS * TAU
        return self.turn_low - slack <= turn <= self.turn_high + slack

    def boundary_leg(self, pose: Pose2D, point: tuple[float, float], low: bool) -> Leg:
        curvature = self.curvature_low if low else self.curvature_high
        leg = (
            arc_line_to_point(pose, point, curvature, self.side)
            if self.family == ARC_LINE
            else line_arc_to_point(pose, point, curvature)
        )
        assert isinstance(leg, Leg), leg
        return leg


@dataclass(frozen=True)
class ExitChoice:
    """The leg to a waypoint and why its exit heading was chosen."""

    leg: Leg
    kind: str  # "toward_next", "cone_boundary", "turn_away_and_back", "end_path"


def _sides(px: float, py: float, scale: float) -> tuple[int, ...]:
    if abs(py) > EPS * scale:
        return (1,) if py > 0.0 else (-1,)
    return (1, -1)  # on the tangent line: straight ahead, or behind with both turns possible


def reachable_headings(
    pose: Pose2D, point: tuple[float, float], bounds: CurvatureBounds
) -> list[HeadingInterval]:
    """The cone of exit headings at `point` reachable from `pose` by one tangent join."""
    px, py_signed = pose.to_local(point[0], point[1])
    scale = math.hypot(px, py_signed)
    intervals = []
    for side in _sides(px, py_signed, scale):
        py = side * py_signed
        if py <= EPS * scale:
            if px > 0.0:  # straight ahead: only the line reaches it
                intervals.append(HeadingInterval(side, ARC_LINE, 0.0, 0.0, 0.0, 0.0))
                break
            single = 0.0  # straight behind: no single arc; the turn is bounded by the tightest
        else:
            single = chord_curvature(px, py)
        low_k = max(single, bounds.arc_min)
        high_k = bounds.arc_max
        if low_k == 0.0:
            low_k = high_k
        if low_k > high_k:
            continue
        # Arc then line: the heading change falls as the curvature rises.
        turn_tight = _arc_line_heading(px, py, high_k)
        turn_wide = _arc_line_heading(px, py, low_k)
        intervals.append(HeadingInterval(side, ARC_LINE, turn_tight, turn_wide, high_k, low_k))
        # Line then arc (point ahead): heading change 2 asin(sqrt(k y / 2)) rises with k.
        if px > 0.0:
            top_k = min(high_k, 2.0 / py)
            if low_k <= top_k:
                intervals.append(
                    HeadingInterval(
                        side,
                        LINE_ARC,
                        _line_arc_turn(py, low_k),
                        _line_arc_turn(py, top_k),
                        low_k,
                        top_k,
                    )
                )
    return intervals


def _arc_line_heading(px: float, py: float, k: float) -> float:
    solved = arc_line_turn(px, py, k)
    assert solved is not None, "the point lies outside every circle with k >= the single arc's"
    return solved[0]


def _line_arc_turn(py: float, k: float) -> float:
    return 2.0 * math.asin(min(math.sqrt(k * py / 2.0), 1.0))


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
    pose: Pose2D,
    point: tuple[float, float],
    next_point: tuple[float, float],
    bounds: CurvatureBounds,
    model: ForceModel,
    weights: CostWeights,
    previous_curvature: float | None = None,
) -> ExitChoice | NoSolution:
    """The leg from `pose` to `point` whose exit heading looks ahead to `next_point`."""
    toward = math.atan2(next_point[1] - point[1], next_point[0] - point[0])
    cone = reachable_headings(pose, point, bounds)
    if not cone:
        return _turn_away_and_back(pose, point, bounds)

    def cost(choice: ExitChoice) -> float:
        return window_cost(choice.leg, next_point, bounds, model, weights, previous_curvature)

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
    leg: Leg,
    next_point: tuple[float, float] | None,
    bounds: CurvatureBounds,
    model: ForceModel,
    weights: CostWeights,
    previous_curvature: float | None = None,
) -> float:
    """Cost of a leg plus a closed-form estimate of the next one to `next_point` (none for the
    last leg): the cheaper end of its arc + line family (the single arc, the tightest arc +
    line), or turning away and back."""
    own = pieces_cost(list(leg.pieces), model, weights, previous_curvature)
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
    return own + min(pieces_cost(list(after.pieces), model, weights, last) for after in afters)


def cone_legs(
    pose: Pose2D, point: tuple[float, float], bounds: CurvatureBounds, samples: int
) -> list[Leg]:
    """Legs to `point` spread over its whole cone of exit headings: in each family `samples`
    + 1 curvatures evenly from one end of its range to the other, and turning away and back
    when there is no cone. The alternatives where the look-ahead's own leg meets an obstacle."""
    cone = reachable_headings(pose, point, bounds)
    legs = []
    for interval in cone:
        low = min(interval.curvature_low, interval.curvature_high)
        high = max(interval.curvature_low, interval.curvature_high)
        for j in range(samples + 1):
            k = low + (high - low) * j / samples
            leg = (
                arc_line_to_point(pose, point, k, interval.side)
                if interval.family == ARC_LINE
                else line_arc_to_point(pose, point, k)
            )
            if isinstance(leg, Leg):
                legs.append(leg)
    if not cone and bounds.arc_min <= bounds.arc_max:
        leg = turn_away_and_back(pose, point, bounds.arc_max)
        if isinstance(leg, Leg):
            legs.append(leg)
    return legs


def end_path(
    pose: Pose2D,
    point: tuple[float, float],
    bounds: CurvatureBounds,
    model: ForceModel,
    weights: CostWeights,
    previous_curvature: float | None = None,
) -> ExitChoice | NoSolution:
    """The last leg: arc then line to `point`, the curvature minimising work plus changes.

    The family runs from the single arc (MP III) to the tightest arc + line (modified MP II);
    scipy's bounded Brent search finds the interior minimum, compared against both ends.
    """
    families = [i for i in reachable_headings(pose, point, bounds) if i.family == ARC_LINE]
    if not families:
        return _turn_away_and_back(pose, point, bounds)

    def cost(leg: Leg) -> float:
        return pieces_cost(list(leg.pieces), model, weights, previous_curvature)

    candidates = []
    for interval in families:
        low, high = interval.curvature_high, interval.curvature_low  # widest .. tightest
        low, high = min(low, high), max(low, high)

        def leg_at(k: float, side: int = interval.side) -> Leg:
            leg = arc_line_to_point(pose, point, k, side)
            assert isinstance(leg, Leg), leg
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
