"""`mode: optimal`: the exit headings at all waypoints chosen for the whole plan's cost; never
worse than the look-ahead plan. In 2D as below; in 3D by rollout (`optimise_3d`).

Between two poses (waypoint and heading) the leg is the cheapest of a closed-form family: the
tangent joins (MP V, an arc and a line, either order, either side) and Dubins' six words with
arcs of the tightest allowed curvature. Over H candidate headings per waypoint, dynamic
programming over the chain finds the cheapest sequence of headings exactly, in O(n H^2) leg
costs, evaluated with numpy for all legs and heading pairs at once. The candidates are a
uniform grid plus the headings that matter where waypoints are close: the look-ahead's exits
and the chord directions (a few millimetres apart under a 30 mm radius, only a narrow range of
headings passes without a loop, and a uniform grid misses it). Legs that break the margin are
struck out and the program is solved again until every chosen leg keeps it.

The result is then made continuous by zooming: the program is solved again over a finer lattice
around the chosen headings, ZOOM_POINTS per waypoint spanning one previous lattice step either
side, and the heading a single arc from the chosen heading before reaches (where the cost has a
kink: a leg's line shrinking to nothing saves its curvature change), for all waypoints together
(a joint move, not one heading at a time), until the step is below ZOOM_RESOLUTION, a round
finds nothing cheaper (the plan is then the best of its lattice: a local minimum to within one
step) or a round gains less than ZOOM_GAIN of the cost (the gains shrink with the lattice). The
chosen headings stay on every lattice, and a round's plan is taken only when it is cheaper. The
look-ahead plan is the fallback: the cheaper of the two is returned.
"""

from __future__ import annotations

import contextlib
import itertools
import math

import numpy as np

from needle_planner.geometry.frames import TAU, Pose2D
from needle_planner.model.objective import pieces_cost
from needle_planner.primitives.closed_form import (
    EPS,
    MAX_RADIUS_RATIO,
    MIN_PIECE,
    Leg,
    _leg,
    tangent_join,
    tangent_join_solutions,
)
from needle_planner.search.spatial import bending_twist, plane_obstacles

HEADINGS = 36  # uniform grid headings per waypoint (10 degrees apart), before zooming
ZOOM_POINTS = 17  # lattice headings per waypoint in a zoom round (odd: the chosen one is kept)
ZOOM_RESOLUTION = 1e-6  # rad: zooming stops when the lattice step is below this,
ZOOM_GAIN = 1e-4  # or when a round lowers the cost by less than this fraction (0.01 %)
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
# Dubins words use the tightest allowed curvature only: arcs half as tight were tried too, and
# no plan of bench_planner's came out cheaper with them.
SIDES = (1, -1)  # tangent joins turning left, right
ROUNDS = 200  # most re-solves after striking out colliding legs
GRID_MATCH = 1.001  # a built leg may cost this much more than the grid said


END_POSITION_TOLERANCE = 1e-8  # m, a tenth of the verifier's
END_HEADING_TOLERANCE = 1e-7  # rad, the verifier's (dropped pieces turn by up to 3.3e-8 each)
# Turns of a Dubins word within this (rad) of a full turn are rounding (a heading 1e-18 rad to
# the wrong side of the chord), not loops: they are taken as no turn, which moves the leg's end
# by 1e-10 of the radius, inside LegFamily.leg's check.
TURN_EPS = 1e-10


class _Scalar:
    """numpy's functions used below, for plain floats (numpy's are slow on scalars), and the
    turn of a Dubins word wrapped to [0, 2 pi)."""

    sin, cos, arctan2 = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.atan2)

    @staticmethod
    def sqrt(x):
        return math.sqrt(x) if x >= 0.0 else math.nan

    @staticmethod
    def arccos(x):
        return math.acos(x) if -1.0 <= x <= 1.0 else math.nan

    @staticmethod
    def wrap(x):
        x %= TAU
        return 0.0 if x > TAU - TURN_EPS else x

    @staticmethod
    def errstate(**_):
        return contextlib.nullcontext()


class _Array:
    """The same for numpy arrays (NaN outside sqrt's and arccos' domains)."""

    sin, cos, arctan2, sqrt, arccos = np.sin, np.cos, np.arctan2, np.sqrt, np.arccos
    errstate = np.errstate

    @staticmethod
    def wrap(x):
        """x wrapped as _Scalar.wrap does (numpy's floor-mod % is ten times slower)."""
        x = x - TAU * np.floor(x * (1.0 / TAU))
        return np.where(x > TAU - TURN_EPS, 0.0, x)


def _dubins(alpha, beta, d, only=WORDS):
    """Normalised Dubins words (t, p, q: arrays, or floats for float input; NaN where a word
    does not exist) for a start heading alpha and goal heading beta relative to the chord,
    chord length d in radii; the words in `only` (all six by default)."""
    xp = _Scalar if isinstance(alpha, float) else _Array
    sa, sb, ca, cb = xp.sin(alpha), xp.sin(beta), xp.cos(alpha), xp.cos(beta)
    cab = ca * cb + sa * sb  # cos(alpha - beta), from the factors (cheaper on a grid)
    wrap = xp.wrap
    out = {}
    with xp.errstate(invalid="ignore"):
        if "LSL" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
            t1 = xp.arctan2(cb - ca, d + sa - sb)
            out["LSL"] = (wrap(t1 - alpha), xp.sqrt(p_sq), wrap(beta - t1))
        if "RSR" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
            t1 = xp.arctan2(ca - cb, d - sa + sb)
            out["RSR"] = (wrap(alpha - t1), xp.sqrt(p_sq), wrap(t1 - beta))
        if "LSR" in only:
            p = xp.sqrt(-2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb))
            t2 = xp.arctan2(-ca - cb, d + sa + sb) - xp.arctan2(-2.0, p)
            out["LSR"] = (wrap(t2 - alpha), p, wrap(t2 - beta))
        if "RSL" in only:
            p = xp.sqrt(d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb))
            t2 = xp.arctan2(ca + cb, d - sa - sb) - xp.arctan2(2.0, p)
            out["RSL"] = (wrap(alpha - t2), p, wrap(beta - t2))
        if "RLR" in only:
            p = wrap(TAU - xp.arccos((6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0))
            t = wrap(alpha - xp.arctan2(ca - cb, d - sa + sb) + p / 2.0)
            out["RLR"] = (t, p, wrap(alpha - beta - t + p))
        if "LRL" in only:
            p = wrap(TAU - xp.arccos((6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0))
            t = wrap(-alpha - xp.arctan2(ca - cb, d + sa - sb) + p / 2.0)
            out["LRL"] = (t, p, wrap(beta - alpha - t + p))
    return out


class LegFamily:
    """The closed-form legs between two poses, their costs on heading grids and their pieces.
    A kind is a Dubins word or a turning side of the tangent joins (of whose two orders at
    most one exists between two poses)."""

    def __init__(self, bounds, model, weights) -> None:
        self.bounds, self.model, self.weights = bounds, model, weights
        words = list(WORDS) if bounds.allows(bounds.arc_max) else []
        self.kinds = words + list(SIDES)

    def _arc_cost(self, k, length):
        """Work of arcs of |k| and length (arrays), inf where k is outside the bounds."""
        k = np.nan_to_num(np.abs(k), nan=np.inf)
        slack = 1e-12 * self.bounds.arc_max
        inside = (k >= self.bounds.arc_min - slack) & (k <= self.bounds.arc_max + slack)
        force = self.model.forces(np.where(inside, k, self.bounds.arc_max))
        return np.where(inside, length * force, np.inf)

    def costs(self, starts, points, a, b):
        """Cost (len(kinds), n, A, B) of each kind of leg i from (starts[i], heading a[i, :])
        to (points[i], heading b[i, :]): starts and points (n, 2) arrays of positions, a and
        b (n, A) and (n, B) headings; inf where the kind does not exist."""
        dx = (points[:, 0] - starts[:, 0])[:, None, None]
        dy = (points[:, 1] - starts[:, 1])[:, None, None]
        a, b = a[:, :, None], b[:, None, :]
        w = self.weights
        shape = (dx.shape[0], a.shape[1], b.shape[2])
        out = []
        k = self.bounds.arc_max
        words = {}
        if WORDS[0] in self.kinds:
            tightest = self.model.tendon_force(k)  # the force of every Dubins arc
            theta = np.arctan2(dy, dx)
            chord = np.hypot(dx, dy) * k
            # The three-arc words need the chord within two diameters.
            only = WORDS if chord.min() < 4.0 else WORDS[:4]
            words = _dubins(a - theta, b - theta, chord, only)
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
                # Pieces the leg keeps (_leg drops shorter ones): one change between each two.
                pieces = (t > MIN_PIECE * k) * 1 + (p > MIN_PIECE * k) + (q > MIN_PIECE * k)
                cost = (w.insertion_force * (arcs + line) + tightest * arcs
                        + w.curvature_change * np.maximum(pieces - 1, 0))
            else:
                px, py = ca * dx + sa * dy, kind * (ca * dy - sa * dx)
                # The turn toward this side, with its sine and 1 - cos from the factors.
                phi = _Array.wrap(kind * (b - a))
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
                    cost = (w.insertion_force * (arc + line) + self._arc_cost(1.0 / r, arc)
                            + w.curvature_change * (line > MIN_PIECE))  # no line: one arc
            out.append(np.where(np.isfinite(cost), cost, np.inf))
        return np.stack([np.broadcast_to(c, shape) for c in out])

    def leg(self, index: int, start: Pose2D, point, heading: float) -> Leg | None:
        """The leg of kind `index` to (point, heading), built and checked to end there."""
        kind = self.kinds[index]
        dx, dy = point[0] - start.x, point[1] - start.y
        if kind in WORDS:
            k = self.bounds.arc_max
            theta = math.atan2(dy, dx)
            t, p, q = _dubins((start.heading - theta) % TAU, (heading - theta) % TAU,
                              math.hypot(dx, dy) * k, (kind,))[kind]
            if not all(math.isfinite(x) for x in (t, p, q)):
                return None
            turn = {"L": k, "R": -k, "S": 0.0}
            leg = _leg(start, 1, [(turn[c], x / k) for c, x in zip(kind, (t, p, q),
                                                                     strict=True)])
        else:
            leg = tangent_join(start, point, heading, self.bounds, side=kind)
            if not isinstance(leg, Leg):
                return None
        # The leg ends at the point with the heading, but for the pieces _leg drops (shorter
        # than MIN_PIECE: each moves the end by at most that and turns it by k times that).
        end = leg.end
        if (math.hypot(end.x - point[0], end.y - point[1]) > END_POSITION_TOLERANCE
                or abs(math.remainder(end.heading - heading, TAU)) > END_HEADING_TOLERANCE):
            return None
        return leg


def optimise(start: Pose2D, points, fallback, keeps_margin, bounds, model, weights):
    """The legs (one list per waypoint) of the cheapest plan found: the dynamic program over
    candidate headings, zoomed, or `fallback` (the look-ahead's legs per waypoint, or None when
    it found none) when that is cheaper or the program finds nothing; None when neither has
    a plan."""
    family = LegFamily(bounds, model, weights)
    step = TAU / HEADINGS
    grids = np.full((len(points) + 1, HEADINGS + 4), float(start.heading))
    grids[1:, :HEADINGS] = np.arange(HEADINGS) * step
    grids[1:, HEADINGS:] = _informed_headings(start, points, fallback)
    legs = _solve(family, start, points, grids, keeps_margin)
    if legs is None:
        return fallback
    cost = _cost(legs, model, weights)
    width = step
    while width > ZOOM_RESOLUTION:
        offsets = np.linspace(-width, width, ZOOM_POINTS)
        headings = np.array([start.heading] + [leg.end.heading for leg in legs])
        # The lattice, and the heading a single arc from the chosen one before reaches: where
        # cost has a kink (a line of the leg shrinking to nothing saves a curvature change).
        arcs = np.concatenate([[start.heading], _arc_headings(start, points, headings)])
        grids = np.column_stack([headings[:, None] + offsets, arcs])
        grids[0] = start.heading
        zoomed = _solve(family, start, points, grids, keeps_margin)
        gain = -math.inf if zoomed is None else cost - _cost(zoomed, model, weights)
        if gain <= 0.0:
            break  # the best of its lattice: a local minimum to within a lattice step
        legs, cost = zoomed, cost - gain
        if gain < ZOOM_GAIN * cost:
            break  # converged: finer lattices gain less still
        width *= 2.0 / (ZOOM_POINTS - 1)
    if fallback is None or cost < _cost([leg for group in fallback for leg in group], model,
                                        weights):
        return [[leg] for leg in legs]
    return fallback


def _informed_headings(start, points, fallback):
    """(n, 4) headings at each waypoint: the look-ahead's exit (if it has a plan), the chord
    in, the chord out and the chord from the waypoint before to the one after (the chord in
    where one is missing)."""
    positions = [(start.x, start.y), *points]
    out = []
    for i in range(1, len(positions)):
        before, here = positions[i - 1], positions[i]
        after = positions[i + 1] if i + 1 < len(positions) else here
        chord_in = math.atan2(here[1] - before[1], here[0] - before[0])
        chord_out = (math.atan2(after[1] - here[1], after[0] - here[0]) if after != here
                     else chord_in)
        across = (math.atan2(after[1] - before[1], after[0] - before[0]) if after != here
                  else chord_in)
        exit_heading = chord_in if fallback is None else fallback[i - 1][-1].end.heading
        out.append([exit_heading, chord_in, chord_out, across])
    return np.array(out) % TAU


def _arc_headings(start, points, headings):
    """(n,) the heading a single arc from each pose (the point before, at `headings`, row 0 the
    entry) reaches each point with: twice the chord's direction less the start heading."""
    before = np.array([(start.x, start.y), *points[:-1]])
    here = np.asarray(points, dtype=float)
    chords = np.arctan2(here[:, 1] - before[:, 1], here[:, 0] - before[:, 0])
    return (2.0 * chords - headings[:-1]) % TAU


def _solve(family, start, points, grids, keeps_margin):
    """The cheapest legs through the points over the (n + 1, H) candidate headings (row 0 the
    entry heading, repeated), every leg built, costing what the grid said and keeping the
    margin; None when there is none within ROUNDS strike-outs."""
    n = len(points)
    targets = np.asarray(points, dtype=float)
    sources = np.concatenate([[[start.x, start.y]], targets[:-1]])
    costs = family.costs(sources, targets, grids[:-1], grids[1:])
    kind = costs.argmin(axis=0)  # (n, H, H): the cheapest kind per heading pair
    best = np.take_along_axis(costs, kind[None], axis=0)[0]
    chain = _Chain(best)
    built: dict = {}  # (kind, start pose, waypoint index, heading) -> leg keeping the margin

    def build(i, k, pose, heading, estimate):
        """The leg, if it keeps the margin and costs what the grid said (a turn a hair under a
        full turn in the grid's rounding is a loop when built: struck out, not taken)."""
        key = (k, pose, i, heading)
        if key not in built:
            leg = family.leg(k, pose, points[i], heading)
            ok = leg is not None and pieces_cost(list(leg.pieces), family.model,
                                                 family.weights) <= estimate * GRID_MATCH
            built[key] = leg if ok and keeps_margin(leg) else None
        return built[key]

    for _ in range(ROUNDS):
        picks = chain.cheapest()
        if picks is None:
            return None
        # Every chosen leg is built and checked, its kinds cheapest first from the pose the leg
        # before really ends in (a kind can fail from there by a rounding of its start, cost
        # more than the grid said, or break the margin); kinds that fail are struck out, and
        # where a costlier one had to be taken, or none works (its successor is then built
        # from the pose it was to end in), the program is solved again.
        legs, changed, pose = [], [], start
        for i in range(n):
            ia, ib = picks[i], picks[i + 1]
            heading = float(grids[i + 1, ib])
            leg = None
            for k in np.argsort(costs[:, i, ia, ib], kind="stable"):
                if not np.isfinite(costs[k, i, ia, ib]):
                    break
                leg = build(i, int(k), pose, heading, float(costs[k, i, ia, ib]))
                if leg is not None:
                    break
                costs[k, i, ia, ib] = np.inf  # struck out
            if costs[kind[i, ia, ib], i, ia, ib] == np.inf:  # the program's kind failed
                kind[i, ia, ib] = costs[:, i, ia, ib].argmin()
                best[i, ia, ib] = costs[kind[i, ia, ib], i, ia, ib]
                changed.append(i)
            legs.append(leg)
            pose = leg.end if leg is not None else Pose2D(*points[i], heading)
        if not changed:
            return legs
        chain.changed(changed[0])
    return None


class _Chain:
    """Dynamic program over leg costs best (n, H, H), from heading 0 of the first row; after a
    change of best[i] only the values from leg i on are computed again."""

    def __init__(self, best) -> None:
        self.best = best
        start = np.full(best.shape[1], np.inf)
        start[0] = 0.0
        self.values = [start]  # values[i]: cheapest cost to each heading of pose i
        self.back: list = []

    def changed(self, i: int) -> None:
        del self.values[i + 1:], self.back[i:]

    def cheapest(self):
        """The heading index per pose (entry first), or None when every chain costs inf."""
        columns = np.arange(self.best.shape[2])
        while len(self.back) < len(self.best):
            total = self.values[-1][:, None] + self.best[len(self.back)]
            self.back.append(np.argmin(total, axis=0))
            self.values.append(total[self.back[-1], columns])
        value = self.values[-1]
        if not np.isfinite(value.min()):
            return None
        picks = [int(np.argmin(value))]
        for pointers in self.back[:0:-1]:
            picks.append(int(pointers[picks[-1]]))
        return [0, *picks[::-1]]


def _cost(legs, model, weights) -> float:
    """Work plus the curvature-change penalty of consecutive legs."""
    return pieces_cost([p for leg in legs for p in leg.pieces], model, weights)


# --- 3D -------------------------------------------------------------------------------------
# In 3D a leg's bending plane holds the tangent it starts with and its waypoint, so every exit
# heading moves the planes of all the legs after it, and no program over independent heading
# grids applies. Optimal mode improves on the look-ahead by rollout instead (Bertsekas): at each
# waypoint in turn, every candidate for its leg is completed by the look-ahead itself through
# the remaining waypoints, and the candidate whose completed plan costs least (work, curvature
# changes, twists) is kept. The candidates are the look-ahead's own first ROLLOUT_OPTIONS
# options and the closed-form family's leg with the exit heading moved by each of
# ROLLOUT_OFFSETS; the plan in hand is always one of them, so no step makes it costlier. Passes
# repeat with the offsets ROLLOUT_SHRINK times smaller while one improves the plan.
ROLLOUT_OPTIONS = 3
ROLLOUT_OFFSETS = (-0.5, -0.25, -0.1, 0.1, 0.25, 0.5)  # rad
ROLLOUT_SHRINK = 5.0
ROLLOUT_PASSES = 2  # a third pass gained 0.5 % of cost on bench_3d's scenarios for 40 % time


def optimise_3d(entry, previous, points, legs, options, polyhedra, margin, bounds, model,
                weights):
    """The (twist, pieces) legs of the cheapest plan the rollout (above) finds from the
    look-ahead's `legs`; `legs` when nothing is cheaper. `options(i, state)` yields the
    look-ahead's options ((twist, pieces), end state) for the leg to points[i] from state
    (frame, curvature before it), best first; `entry` is the start frame, `previous` the
    curvature before it (None at the entry)."""
    family = LegFamily(bounds, model, weights)

    def cost(chosen, before) -> float:
        """The plan's cost as its metrics count it: work, curvature changes (a twisted joint
        between different curvatures included) and twists."""
        total = 0.0
        for twist, pieces in chosen:
            total += pieces_cost(list(pieces), model, weights, before)
            total += weights.twist * (twist != 0.0)
            before = pieces[-1][0]
        return total

    def complete(j, state):
        """The look-ahead's legs j.. from state, or None where it finds none."""
        tail = []
        for m in range(j, len(points)):
            option = next(options(m, state), None)
            if option is None:
                return None
            tail.append(option[0])
            state = option[1]
        return tail

    def end_of(frame, twist, pieces):
        frame = frame.twisted(twist) if twist else frame
        for k, s in pieces:
            frame = frame.advance(k, s)
        return frame

    def moved(frame, j, heading):
        """The family's leg to points[j] from frame, its exit `heading` in the leg's plane:
        ((twist, pieces), end state), or None (no leg, or one breaking the margin)."""
        following = points[j + 1] if j + 1 < len(points) else None
        twist = bending_twist(frame, points[j], following)
        plane = frame.twisted(twist) if twist else frame
        gx, gy, _ = plane.to_local(points[j])
        leg = _cheapest(family, (gx, gy), heading, model, weights)
        if leg is None:
            return None
        end = end_of(plane, 0.0, leg.pieces)
        near = [p for p in polyhedra  # an ellipsoid with the leg's ends as foci holds the leg
                if math.dist(p.centre, plane.position) + math.dist(p.centre, end.position)
                <= leg.length + 2.0 * (p.radius + margin)]
        if near and not plane_obstacles(near, plane, margin).keeps_margin_along(
                leg.start, list(leg.pieces)):
            return None
        return (twist, leg.pieces), (end, leg.pieces[-1][0])

    chosen, total = list(legs), cost(legs, previous)
    remaining = [0.0] * (len(points) + 1)  # polyline length from points[j - 1] to the last
    for j in range(len(points) - 1, 0, -1):
        remaining[j] = remaining[j + 1] + math.dist(points[j - 1], points[j])
    scale = 1.0
    for _ in range(ROLLOUT_PASSES):
        improved = False
        frame, before, spent = entry, previous, 0.0
        for j in range(len(points)):
            heading = sum(k * s for k, s in chosen[j][1])
            candidates = list(itertools.islice(options(j, (frame, before)), ROLLOUT_OPTIONS))
            candidates += [c for offset in ROLLOUT_OFFSETS
                           if (c := moved(frame, j, heading + scale * offset)) is not None]
            for leg, state in candidates:
                if leg[0] == chosen[j][0] and tuple(leg[1]) == tuple(chosen[j][1]):
                    continue  # the plan in hand: its completion is the plan
                # Any completion is at least as long as the polyline through what is left.
                floor = weights.insertion_force * remaining[j + 1]
                if spent + cost([leg], before) + floor >= total:
                    continue
                tail = complete(j + 1, state)
                if tail is None:
                    continue
                trial = spent + cost([leg, *tail], before)
                if trial < total * (1.0 - 1e-12):
                    chosen[j:], total, improved = [leg, *tail], trial, True
            spent += cost([chosen[j]], before)
            frame = end_of(frame, *chosen[j])
            before = chosen[j][1][-1][0]
        if not improved:
            break
        scale /= ROLLOUT_SHRINK
    return chosen


def _cheapest(family, point, heading, model, weights) -> Leg | None:
    """The cheapest leg of the family from the origin heading along +x to (point, heading)."""
    origin = Pose2D(0.0, 0.0, 0.0)
    best, best_cost = None, math.inf
    for index in range(len(family.kinds)):
        leg = family.leg(index, origin, point, heading)
        if leg is None or not leg.pieces:
            continue
        cost = pieces_cost(list(leg.pieces), model, weights)
        if cost < best_cost:
            best, best_cost = leg, cost
    return best
