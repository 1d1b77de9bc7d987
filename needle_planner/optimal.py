"""`mode: optimal` in 2D: the exit headings at all waypoints chosen together for the plan's
total cost, then refined continuously; never worse than the look-ahead plan.

Between two poses (waypoint and heading) the leg is the cheapest of a closed-form family: the
tangent joins (MP V, an arc and a line, either order, either side) and Dubins' six words with
arcs of the tightest allowed curvature. With H headings per waypoint, dynamic
programming over the chain finds the cheapest sequence of headings exactly for that grid, in
O(n H^2) leg costs (evaluated with numpy over the whole grid at once). Legs that break the
margin are struck out and the program is solved again until every chosen leg keeps it. Then
each heading in turn is refined by scipy's bounded Brent search within one grid step, with the
same kind of leg on both sides, so the result is not tied to the grid. The look-ahead plan is
the fallback: the cheaper of the two is returned.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from scipy.optimize import minimize_scalar

from needle_planner.cost import pieces_cost
from needle_planner.geometry import TAU, Pose2D
from needle_planner.primitives import EPS, Leg, _leg

HEADINGS = 72  # grid headings per waypoint (5 degrees apart)
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
# Dubins arcs: these fractions of the tightest allowed curvature (half as tight was tried too:
# no plan of bench_planner's came out cheaper with it, and it cost a third more time).
FRACTIONS = (1.0,)
ROUNDS = 50  # most re-solves after striking out colliding legs


class _Scalar:
    """numpy's functions used below, for plain floats (numpy's are slow on scalars)."""

    sin, cos, arctan2 = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.atan2)

    @staticmethod
    def sqrt(x):
        return math.sqrt(x) if x >= 0.0 else math.nan

    @staticmethod
    def arccos(x):
        return math.acos(x) if -1.0 <= x <= 1.0 else math.nan

    @staticmethod
    def where(condition, x, y):
        return x if condition else y

    @staticmethod
    def abs(x):
        return abs(x)

    nan = math.nan

    @staticmethod
    def errstate(**_):
        return contextlib.nullcontext()


def _dubins(alpha, beta, d, only=WORDS):
    """Normalised Dubins words (t, p, q: arrays, or floats for float input; NaN where a word
    does not exist) for a start heading alpha and goal heading beta relative to the chord,
    chord length d in radii; the words in `only` (all six by default)."""
    xp = _Scalar if isinstance(alpha, float) else np
    sa, sb, ca, cb = xp.sin(alpha), xp.sin(beta), xp.cos(alpha), xp.cos(beta)
    cab = xp.cos(alpha - beta)
    out = {}
    with xp.errstate(invalid="ignore"):
        if "LSL" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
            t1 = xp.arctan2(cb - ca, d + sa - sb)
            out["LSL"] = ((-alpha + t1) % TAU, xp.sqrt(p_sq), (beta - t1) % TAU)
        if "RSR" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
            t1 = xp.arctan2(ca - cb, d - sa + sb)
            out["RSR"] = ((alpha - t1) % TAU, xp.sqrt(p_sq), (-beta + t1) % TAU)
        if "LSR" in only:
            p = xp.sqrt(-2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb))
            t2 = xp.arctan2(-ca - cb, d + sa + sb) - xp.arctan2(-2.0, p)
            out["LSR"] = ((-alpha + t2) % TAU, p, (-beta + t2) % TAU)
        if "RSL" in only:
            p = xp.sqrt(d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb))
            t2 = xp.arctan2(ca + cb, d - sa - sb) - xp.arctan2(2.0, p)
            out["RSL"] = ((alpha - t2) % TAU, p, (beta - t2) % TAU)
        if "RLR" in only:
            tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
            p = (TAU - xp.arccos(xp.where(xp.abs(tmp) <= 1.0, tmp, xp.nan))) % TAU
            t = (alpha - xp.arctan2(ca - cb, d - sa + sb) + p / 2.0) % TAU
            out["RLR"] = (t, p, (alpha - beta - t + p) % TAU)
        if "LRL" in only:
            tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
            p = (TAU - xp.arccos(xp.where(xp.abs(tmp) <= 1.0, tmp, xp.nan))) % TAU
            t = (-alpha - xp.arctan2(ca - cb, d + sa - sb) + p / 2.0) % TAU
            out["LRL"] = (t, p, (beta - alpha - t + p) % TAU)
    return out


def _tangent(px, py, phi):
    """Tangent joins in the mirrored frame (target side +y, turn phi in (0, 2 pi)): arrays of
    (radius, line) for arc then line, and for line then arc (NaN where invalid)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        omc = 2.0 * np.sin(phi / 2.0) ** 2
        scale = np.hypot(px, py)
        r1 = (px * np.sin(phi) - py * np.cos(phi)) / omc
        l1 = (py * np.sin(phi) - px * omc) / omc
        ok1 = (r1 > 0.0) & (l1 >= -EPS * scale) & (omc > 0.0)
        r2 = py / omc
        l2 = px - r2 * np.sin(phi)
        ok2 = (r2 > 0.0) & (l2 >= -EPS * scale) & (omc > 0.0)
    return (np.where(ok1, r1, np.nan), np.where(ok1, np.maximum(l1, 0.0), np.nan),
            np.where(ok2, r2, np.nan), np.where(ok2, np.maximum(l2, 0.0), np.nan))


class LegFamily:
    """The closed-form legs between two poses, their costs on grids and their pieces."""

    def __init__(self, bounds, model, weights) -> None:
        self.bounds, self.model, self.weights = bounds, model, weights
        self.kinds = [(word, f) for f in FRACTIONS for word in WORDS
                      if bounds.allows(bounds.arc_max * f)] + [
            (order, side) for order in ("arc_line", "line_arc") for side in (1, -1)]

    def _arc_cost(self, k, length):
        """Work of an arc of |k| and length (arrays), inf where k is outside the bounds."""
        k = np.nan_to_num(np.abs(k), nan=np.inf)
        inside = (k >= self.bounds.arc_min * (1 - 1e-12)) & (k <= self.bounds.arc_max * (1 + 1e-12))
        force = self.model.forces(np.where(inside, k, self.bounds.arc_max))
        return np.where(inside, length * force, np.inf)

    def costs(self, start: Pose2D, point, a, b):
        """Cost (len(kinds), A, B) of each kind from (start position, headings a) to (point,
        headings b), a and b 1D arrays; inf where the kind does not exist."""
        a = np.asarray(a)[:, None]
        b = np.asarray(b)[None, :]
        dx, dy = point[0] - start.x, point[1] - start.y
        theta = math.atan2(dy, dx)
        w = self.weights
        out = []
        words = {}  # fraction -> all six words at once
        for kind, arg in self.kinds:
            if kind in WORDS:
                k = self.bounds.arc_max * arg
                r = 1.0 / k
                if arg not in words:
                    words[arg] = _dubins((a - theta) % TAU, (b - theta) % TAU,
                                         math.hypot(dx, dy) / r)
                t, p, q = words[arg][kind]
                straight = kind[1] == "S"
                arcs = (t + q) * r + (0.0 if straight else p * r)
                line = p * r if straight else 0.0
                cost = (w.insertion_force * (arcs + line) + self._arc_cost(k, arcs)
                        + 2.0 * w.curvature_change)
            else:
                side = arg
                c, s = np.cos(a), np.sin(a)
                px, py = c * dx + s * dy, side * (-s * dx + c * dy)
                phi = (side * (b - a)) % TAU
                r1, l1, r2, l2 = _tangent(px, py, phi)
                r, line = (r1, l1) if kind == "arc_line" else (r2, l2)
                arc = phi * r
                with np.errstate(over="ignore", divide="ignore"):
                    curvature = 1.0 / r  # inf for a radius of nothing: out of bounds below
                cost = (w.insertion_force * (arc + line) + self._arc_cost(curvature, arc)
                        + w.curvature_change)
            out.append(np.where(np.isfinite(cost), cost, np.inf))
        return np.stack([np.broadcast_to(c, (a.shape[0], b.shape[1])) for c in out])

    def leg(self, index: int, start: Pose2D, point, heading: float) -> Leg | None:
        """The leg of kind `index` to (point, heading), built and checked to end there."""
        kind, arg = self.kinds[index]
        dx, dy = point[0] - start.x, point[1] - start.y
        theta = math.atan2(dy, dx)
        if kind in WORDS:
            k = self.bounds.arc_max * arg
            r = 1.0 / k
            t, p, q = _dubins((start.heading - theta) % TAU, (heading - theta) % TAU,
                              math.hypot(dx, dy) / r, (kind,))[kind]
            if not all(math.isfinite(x) for x in (t, p, q)):
                return None
            turn = {"L": k, "R": -k, "S": 0.0}
            leg = _leg(start, 1, [(turn[c], x * r) for c, x in zip(kind, (t, p, q),
                                                                     strict=True)])
        else:
            side = arg
            c, s = math.cos(start.heading), math.sin(start.heading)
            px, py = c * dx + s * dy, side * (-s * dx + c * dy)
            phi = (side * (heading - start.heading)) % TAU
            r1, l1, r2, l2 = (float(x) for x in _tangent(np.float64(px), np.float64(py),
                                                        np.float64(phi)))
            r, line = (r1, l1) if kind == "arc_line" else (r2, l2)
            if not (math.isfinite(r) and self.bounds.allows(1.0 / r)):
                return None
            arc = (1.0 / r, phi * r)
            leg = _leg(start, side, [arc, (0.0, line)] if kind == "arc_line"
                       else [(0.0, line), arc])
        end = leg.end
        scale = max(math.hypot(dx, dy), 1e-9)
        if (math.hypot(end.x - point[0], end.y - point[1]) > 1e-9 * scale
                or abs(math.remainder(end.heading - heading, TAU)) > 1e-9):
            return None
        return leg


def optimise(start: Pose2D, points, fallback, keeps_margin, bounds, model, weights):
    """The legs (one list per waypoint) of the cheapest plan found: the dynamic program over
    headings, refined, or `fallback` (the look-ahead's legs per waypoint) when that is cheaper
    or the program finds nothing."""
    family = LegFamily(bounds, model, weights)
    n = len(points)
    grid = np.arange(HEADINGS) * (TAU / HEADINGS)
    fallback_headings = [group[-1].end.heading for group in fallback]
    grids = [np.array([start.heading])] + [
        np.concatenate([grid, [h % TAU]]) for h in fallback_headings]
    starts_xy = [start] + [Pose2D(p[0], p[1], 0.0) for p in points[:-1]]
    costs = [family.costs(starts_xy[i], points[i], grids[i], grids[i + 1]) for i in range(n)]
    chosen = None
    for _ in range(ROUNDS):
        best = [c.min(axis=0) for c in costs]  # (A, B) cheapest kind per heading pair
        value = np.zeros(1)
        back = []
        for i in range(n):
            total = value[:, None] + best[i]
            back.append(np.argmin(total, axis=0))
            value = total[back[-1], np.arange(total.shape[1])]
        if not np.isfinite(value.min()):
            break
        picks = [int(np.argmin(value))]
        for i in range(n - 1, 0, -1):
            picks.append(int(back[i][picks[-1]]))
        picks = [0] + picks[::-1]  # grid index per pose: entry, then each waypoint
        legs, kinds = [], []
        for i in range(n):
            ia, ib = picks[i], picks[i + 1]
            kind = int(np.argmin(costs[i][:, ia, ib]))
            pose = start if i == 0 else legs[-1].end
            leg = family.leg(kind, pose, points[i], float(grids[i + 1][ib]))
            if leg is None or not keeps_margin(leg):
                costs[i][kind, ia, ib] = np.inf  # struck out: solve again without it
                break
            legs.append(leg)
            kinds.append(kind)
        else:
            chosen = legs
            break
    if chosen is None:
        return fallback
    refined = _refine(start, points, chosen, kinds, family, keeps_margin)
    flat = [leg for group in fallback for leg in group]
    if _cost(refined, model, weights) < _cost(flat, model, weights):
        return [[leg] for leg in refined]
    return fallback


def _cost(legs, model, weights) -> float:
    """Work plus the curvature-change penalty of consecutive legs."""
    return pieces_cost([p for leg in legs for p in leg.pieces], model, weights)


def _refine(start, points, legs, kinds, family, keeps_margin, sweeps: int = 3):
    """Each heading moved to its best within one grid step, each leg keeping its kind (the
    index into family.kinds the program chose it as)."""

    def total(candidate, j=None) -> float:
        """The plan's cost, or only that of legs j - 1 .. j + 2 (what a move of heading j
        changes, its joints' curvature changes included)."""
        window = candidate if j is None else candidate[max(0, j - 1):j + 3]
        return _cost(window, family.model, family.weights)

    step = TAU / HEADINGS
    for _ in range(sweeps):
        before = total(legs)
        for j in range(len(legs)):

            def trial(theta, j=j, current=legs):
                pose = start if j == 0 else current[j - 1].end
                first = family.leg(kinds[j], pose, points[j], theta)
                if first is None or not keeps_margin(first):
                    return math.inf, None
                candidate = list(current)
                candidate[j] = first
                if j + 1 < len(current):
                    second = family.leg(kinds[j + 1], first.end, points[j + 1],
                                        current[j + 1].end.heading)
                    if second is None or not keeps_margin(second):
                        return math.inf, None
                    candidate[j + 1] = second
                return total(candidate, j), candidate

            here = legs[j].end.heading
            now = total(legs, j)
            found = minimize_scalar(lambda t: min(trial(t)[0], 1e300), method="bounded",
                                    bounds=(here - step, here + step), options={"xatol": 1e-8})
            cost, candidate = trial(float(found.x))
            if cost < now:
                legs = candidate
        if before - total(legs) <= 1e-12 * abs(before):
            break
    return legs
