"""The leg families every planner reads: one registry, so a new motion primitive is added here.

Two kinds of family, by what the leg must meet at its end:

- **exit families** (pose -> point, the exit heading free): one arc and one line, in either
  order, parametrised by |curvature| (`ARC_THEN_LINE`: MP IV, from the single arc MP III to the
  tightest arc + line, the modified MP II; `LINE_THEN_ARC`: a line, then an arc that ends at the
  point). The exit headings they reach form the look-ahead's cone (`reachable_headings`), and
  `cone_legs` spreads legs over it. A point inside the tightest turning circle on its side has no
  cone: `turn_away_and_back` (two tightest arcs) is the fallback.
- **join families** (pose -> pose: point and heading): the tangent joins (MP V, either turning
  side) and Dubins' six words with the tightest arcs. `JoinFamilies` costs all of them on heading
  grids at once (optimal mode's program) and builds the chosen one.

Headings in rad, curvatures in 1/m, lengths in m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from needle_planner.geometry.frames import TAU, Pose2D
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.model.objective import Objective
from needle_planner.primitives.closed_form import (
    arc_line_to_point,
    arc_line_turn,
    chord_curvature,
    line_arc_to_point,
    tangent_join,
    tangent_join_solutions,
    turn_away_and_back,
)
from needle_planner.primitives.dubins import WORDS, Arrays, dubins_words
from needle_planner.primitives.legs import (
    EPS,
    MAX_RADIUS_RATIO,
    MIN_PIECE,
    Leg,
    NoSolution,
    mirrored_leg,
)

# --- exit families: pose -> point --------------------------------------------------------------


@dataclass(frozen=True)
class ExitFamily:
    """Legs of one arc and one line to a point, by |curvature| k.

    `leg(pose, point, k, side)` builds one (`side` +1 turns left, -1 right). For the point
    (px, py > 0) in the pose's frame mirrored to the turning side, `turn(px, py, k)` is the
    exit's heading change at curvature k, and `span(px, py, low, high)` the curvatures of the
    family's two ends within [low, high], as (at the smaller heading change, at the larger), or
    None when none of them reaches the point."""

    name: str
    leg: Callable[[Pose2D, tuple[float, float], float, int], Leg | NoSolution]
    turn: Callable[[float, float, float], float]
    span: Callable[[float, float, float, float], tuple[float, float] | None]


def _arc_line_turn(px: float, py: float, k: float) -> float:
    solved = arc_line_turn(px, py, k)
    if solved is None:
        raise ArithmeticError("the point lies inside a circle of at least the single arc's "
                              "curvature")
    return solved[0]


def _line_arc_turn(px: float, py: float, k: float) -> float:
    """A line then an arc: the heading change 2 asin(sqrt(k y / 2)) rises with k."""
    return 2.0 * math.asin(min(math.sqrt(k * py / 2.0), 1.0))


def _line_arc_span(px: float, py: float, low: float, high: float):
    if px <= 0.0:
        return None  # a line then an arc reaches only points ahead
    top = min(high, 2.0 / py)
    return (low, top) if low <= top else None


ARC_THEN_LINE = ExitFamily(
    "arc_line", arc_line_to_point, _arc_line_turn,
    lambda px, py, low, high: (high, low))  # the heading change falls as k rises
LINE_THEN_ARC = ExitFamily("line_arc", line_arc_to_point, _line_arc_turn, _line_arc_span)
EXIT_FAMILIES = (ARC_THEN_LINE, LINE_THEN_ARC)


@dataclass(frozen=True)
class HeadingInterval:
    """Exit headings reachable at a point by one exit family.

    Headings are heading changes from the pose (rad, turning toward `side`: +1 left, -1 right),
    from `turn_low` to `turn_high`, reached with |curvature| `curvature_low` and
    `curvature_high` (1/m) respectively.
    """

    side: int
    family: ExitFamily
    turn_low: float
    turn_high: float
    curvature_low: float
    curvature_high: float

    def contains(self, turn: float) -> bool:
        slack = EPS * TAU
        return self.turn_low - slack <= turn <= self.turn_high + slack

    def boundary_leg(self, pose: Pose2D, point: tuple[float, float], low: bool) -> Leg:
        curvature = self.curvature_low if low else self.curvature_high
        leg = self.family.leg(pose, point, curvature, self.side)
        if not isinstance(leg, Leg):
            raise ArithmeticError(f"a cone boundary has no leg: {leg.reason}")
        return leg


def _sides(px: float, py: float, scale: float) -> tuple[int, ...]:
    if abs(py) > EPS * scale:
        return (1,) if py > 0.0 else (-1,)
    return (1, -1)  # on the tangent line: straight ahead, or behind with both turns possible


def reachable_headings(
    pose: Pose2D, point: tuple[float, float], bounds: CurvatureBounds
) -> list[HeadingInterval]:
    """The cone of exit headings at `point` reachable from `pose` by one arc and one line."""
    px, py_signed = pose.to_local(point[0], point[1])
    scale = math.hypot(px, py_signed)
    intervals = []
    for side in _sides(px, py_signed, scale):
        py = side * py_signed
        if py <= EPS * scale:
            if px > 0.0:  # straight ahead: only the line reaches it
                intervals.append(HeadingInterval(side, ARC_THEN_LINE, 0.0, 0.0, 0.0, 0.0))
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
        for family in EXIT_FAMILIES:
            span = family.span(px, py, low_k, high_k)
            if span is not None:
                intervals.append(HeadingInterval(side, family, family.turn(px, py, span[0]),
                                                 family.turn(px, py, span[1]), *span))
    return intervals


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
            leg = interval.family.leg(pose, point, k, interval.side)
            if isinstance(leg, Leg):
                legs.append(leg)
    if not cone and bounds.arc_min <= bounds.arc_max:
        leg = turn_away_and_back(pose, point, bounds.arc_max)
        if isinstance(leg, Leg):
            legs.append(leg)
    return legs


# --- join families: pose -> pose ---------------------------------------------------------------

SIDES = (1, -1)  # tangent joins turning left, right
# Dubins words use the tightest allowed curvature only: arcs half as tight were tried too, and
# no plan of bench_planner's came out cheaper with them.
END_POSITION_TOLERANCE = 1e-8  # m, a tenth of the verifier's
END_HEADING_TOLERANCE = 1e-7  # rad, the verifier's (dropped pieces turn by up to 3.3e-8 each)


class JoinFamilies:
    """The closed-form legs between two poses, their costs on heading grids and their pieces.
    A kind is a Dubins word or a turning side of the tangent joins (of whose two orders at
    most one exists between two poses)."""

    def __init__(self, bounds: CurvatureBounds, objective: Objective) -> None:
        self.bounds, self.objective = bounds, objective
        words = list(WORDS) if bounds.allows(bounds.arc_max) else []
        self.kinds = words + list(SIDES)

    def costs(self, starts, points, a, b):
        """Cost (len(kinds), n, A, B) of each kind of leg i from (starts[i], heading a[i, :])
        to (points[i], heading b[i, :]): starts and points (n, 2) arrays of positions, a and
        b (n, A) and (n, B) headings; inf where the kind does not exist."""
        dx = (points[:, 0] - starts[:, 0])[:, None, None]
        dy = (points[:, 1] - starts[:, 1])[:, None, None]
        a, b = a[:, :, None], b[:, None, :]
        objective = self.objective
        shape = (dx.shape[0], a.shape[1], b.shape[2])
        out = []
        k = self.bounds.arc_max
        words = {}
        if WORDS[0] in self.kinds:
            tightest = objective.model.tendon_force(k)  # the force of every Dubins arc
            theta = np.arctan2(dy, dx)
            chord = np.hypot(dx, dy) * k
            # The three-arc words need the chord within two diameters.
            only = WORDS if chord.min() < 4.0 else WORDS[:4]
            words = dubins_words(a - theta, b - theta, chord, only)
        sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        sin_turn, cos_turn = sb * ca - cb * sa, cb * ca + sb * sa  # of b - a
        half = np.sin(b / 2.0) * np.cos(a / 2.0) - np.cos(b / 2.0) * np.sin(a / 2.0)
        one_minus_cos = 2.0 * half * half
        for kind in self.kinds:
            if kind in WORDS:
                if kind not in words:
                    out.append(np.full(shape, np.inf))
                    continue
                t, p, q = words[kind]
                arcs = (t + q + (0.0 if kind[1] == "S" else p)) / k
                line = p / k if kind[1] == "S" else 0.0
                # Pieces the leg keeps (mirrored_leg drops shorter ones): one change between
                # each two.
                pieces = (t > MIN_PIECE * k) * 1 + (p > MIN_PIECE * k) + (q > MIN_PIECE * k)
                cost = objective.grid_cost(arcs, line, tightest * arcs, np.maximum(pieces - 1, 0))
            else:
                px, py = ca * dx + sa * dy, kind * (ca * dy - sa * dx)
                # The turn toward this side, with its sine and 1 - cos from the factors.
                phi = Arrays.wrap(kind * (b - a))
                with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                    r1, l1, r2, l2 = tangent_join_solutions(px, py, kind * sin_turn, cos_turn,
                                                            one_minus_cos)
                    scale = np.hypot(px, py)
                    # As tangent_join: r > 0, l >= 0, and no radius beyond MAX_RADIUS_RATIO
                    # times the distance (a turn of nothing, left to the straight words).
                    largest = MAX_RADIUS_RATIO * scale
                    first = (r1 > 0.0) & (r1 < largest) & (l1 >= -EPS * scale)
                    second = (r2 > 0.0) & (r2 < largest) & (l2 >= -EPS * scale)
                    valid = (first | second) & (phi > 0.0)
                    r = np.where(valid, np.where(first, r1, r2), np.nan)
                    line = np.maximum(np.where(first, l1, l2), 0.0)
                    arc = phi * r
                    cost = objective.grid_cost(arc, line, objective.arc_work(1.0 / r, arc,
                                                                             self.bounds),
                                               line > MIN_PIECE)  # no line: one arc
            out.append(np.where(np.isfinite(cost), cost, np.inf))
        return np.stack([np.broadcast_to(c, shape) for c in out])

    def leg(self, index: int, start: Pose2D, point, heading: float) -> Leg | None:
        """The leg of kind `index` to (point, heading), built and checked to end there."""
        kind = self.kinds[index]
        dx, dy = point[0] - start.x, point[1] - start.y
        if kind in WORDS:
            k = self.bounds.arc_max
            theta = math.atan2(dy, dx)
            t, p, q = dubins_words((start.heading - theta) % TAU, (heading - theta) % TAU,
                                   math.hypot(dx, dy) * k, (kind,))[kind]
            if not all(math.isfinite(x) for x in (t, p, q)):
                return None
            turn = {"L": k, "R": -k, "S": 0.0}
            leg = mirrored_leg(start, 1, [(turn[c], x / k)
                                          for c, x in zip(kind, (t, p, q), strict=True)])
        else:
            leg = tangent_join(start, point, heading, self.bounds, side=kind)
            if not isinstance(leg, Leg):
                return None
        # The leg ends at the point with the heading, but for the pieces mirrored_leg drops
        # (shorter than MIN_PIECE: each moves the end by at most that and turns it by k times
        # that).
        end = leg.end
        if (math.hypot(end.x - point[0], end.y - point[1]) > END_POSITION_TOLERANCE
                or abs(math.remainder(end.heading - heading, TAU)) > END_HEADING_TOLERANCE):
            return None
        return leg

    def cheapest(self, point, heading: float) -> Leg | None:
        """The cheapest leg of every kind from the origin heading along +x to (point,
        heading)."""
        origin = Pose2D(0.0, 0.0, 0.0)
        best, best_cost = None, math.inf
        for index in range(len(self.kinds)):
            leg = self.leg(index, origin, point, heading)
            if leg is None or not leg.pieces:
                continue
            cost = self.objective.pieces_cost(list(leg.pieces))
            if cost < best_cost:
                best, best_cost = leg, cost
        return best
