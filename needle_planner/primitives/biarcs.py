"""Biarcs: two arcs in two planes from one tangent to another, the 3D legs in closed form that
reach a waypoint along any exit tangent.

From P0 with unit tangent T0 to P1 with unit tangent T1 (chord v = P1 - P0), a biarc is an arc
from (P0, T0) to a joint J with tangent U, then an arc from (J, U) to (P1, T1). Each arc lies in
its own plane: the ribbon twists onto the first arc's plane at P0 and onto the second's at J.
The construction (Bolton 1975; in 3D Sharrock 1985): with tangent lengths a, b > 0, the points
Q0 = P0 + a T0 and Q1 = P1 - b T1, and U = (Q1 - Q0) / (a + b), J = Q0 + a U, both arcs exist
exactly when |Q1 - Q0| = a + b, that is

    v.v - 2 a v.T0 - 2 b v.T1 - 2 a b (1 - T0.T1) = 0.

For a ratio rho = a / b this is a quadratic in a with A = 2 (1 - T0.T1) / rho >= 0 and
B = 2 (v.T0 + v.T1 / rho), whose one positive root is a = 2 v.v / (B + sqrt(B^2 + 4 A v.v))
(none when A = 0 and B <= 0: parallel tangents pointing away from the chord). Each arc turns by
theta (cos theta = T0.U, then U.T1) over tangent length a (then b): its curvature is
tan(theta / 2) / a and its length theta a / tan(theta / 2), a line of 2 a when theta = 0.
The ratio is the family's one free parameter; callers sample it (RATIOS).

Arcs turning by more than MAX_TURN are refused: as theta nears pi the tangent lengths grow
without bound (parallel tangents facing each other ask for two half circles of any size) and
the construction loses its precision; such a leg is a loop, which the planar families build.
"""

from __future__ import annotations

import math

import numpy as np

from needle_planner.geometry.frames import Frame
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.model.objective import Objective

RATIOS = (0.5, 1.0, 2.0)  # a / b: the joint early, midway, late
STRAIGHT = 1e-7  # rad: an arc turning less than this is a line (the grid's cosines resolve 1e-8)
MAX_TURN = 0.75 * math.pi  # rad, the most one arc of a biarc turns
END_TOLERANCE = 1e-9  # m, and rad: a built biarc ends this close to its target, or is refused


def biarc_costs(objective: Objective, bounds: CurvatureBounds, chord, starts, ends,
                ratio: float) -> np.ndarray:
    """(N, M) cost of the biarc of `ratio` along `chord` (3,) from each unit tangent of
    `starts` (N, 3) to each of `ends` (M, 3): the pieces' cost with one curvature change and
    the twist at the joint (not the twist onto the first arc's plane; none where the second
    piece is a line); inf where there is no biarc, an arc turns by more than MAX_TURN or its
    curvature is out of `bounds`. The built biarc costs this, or less where both arcs fall in
    one plane with one curvature (no twist, no change) or both are lines (no change)."""
    chord = np.asarray(chord, dtype=float)
    vv = float(chord @ chord)
    vt = (starts @ chord)[:, None]
    vT = (ends @ chord)[None, :]
    c = np.minimum(starts @ ends.T, 1.0)  # unit vectors' cosines, rounded up at most
    quadratic = 2.0 * (1.0 - c) / ratio
    linear = 2.0 * (vt + vT / ratio)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # inf, nan: no biarc
        denominator = linear + np.sqrt(linear * linear + 4.0 * quadratic * vv)
        a = np.where(denominator > 0.0, 2.0 * vv / denominator, np.nan)
        b = a / ratio
        total = a + b
        work = np.zeros_like(c)
        length = np.zeros_like(c)
        bends = []
        for cosine, tangent_length in (((vt - a - b * c) / total, a), ((vT - a * c - b) / total,
                                                                        b)):
            theta = np.arccos(np.clip(cosine, -1.0, 1.0))
            half = np.tan(theta / 2.0)
            curved = theta >= STRAIGHT
            arc = np.where(curved, theta * tangent_length / np.where(curved, half, 1.0),
                           2.0 * tangent_length)
            work = work + np.where(curved, objective.arc_work(half / tangent_length, arc, bounds),
                                   0.0)
            work = np.where(theta > MAX_TURN, np.inf, work)
            length = length + arc
            bends.append(curved)
        changes = bends[0] | bends[1]
        cost = (objective.grid_cost(length, 0.0, work, changes)
                + objective.weights.twist * bends[1])
    return np.where(np.isfinite(cost) & (a > 0.0), cost, np.inf)


def biarc(frame: Frame, point, tangent, ratio: float, bounds: CurvatureBounds):
    """The biarc of `ratio` from `frame` (its position and x axis) to `point` arriving along
    the unit `tangent`, as (twist, pieces) parts (one per arc); None when there is none, an
    arc's curvature is out of `bounds`, or the built parts miss the target."""
    t0 = np.array(frame.axis(0))
    t1 = np.asarray(tangent, dtype=float)
    chord = np.asarray(point, dtype=float) - np.array(frame.position)
    vv = float(chord @ chord)
    c = min(1.0, float(t0 @ t1))
    quadratic = 2.0 * (1.0 - c) / ratio
    linear = 2.0 * (float(chord @ t0) + float(chord @ t1) / ratio)
    denominator = linear + math.sqrt(linear * linear + 4.0 * quadratic * vv)
    if not denominator > 0.0:
        return None
    a = 2.0 * vv / denominator
    b = a / ratio
    if not (math.isfinite(a) and a > 0.0):
        return None  # a denominator next to nothing: no biarc this close to degenerate
    with np.errstate(over="ignore", invalid="ignore"):  # tangent lengths near the float limit
        joint = chord - a * t0 - b * t1
        norm = float(np.linalg.norm(joint))
    if not (math.isfinite(norm) and norm > 0.0):
        return None
    joint /= norm
    parts, current = [], frame
    for before, after, tangent_length in ((t0, joint, a), (joint, t1, b)):
        part = _arc(current, before, after, tangent_length, bounds)
        if part is None:
            return None
        twist, piece = part
        current = (current.twisted(twist) if twist else current).advance(*piece)
        parts.append((twist, (piece,)))
    # An arc turning less than STRAIGHT is built as a line (as the cost grid takes it), which
    # ends up to its tangent lengths times that angle off the arc's end, and leaves the part
    # after it heading that angle off along its own length: twice the tangent lengths times
    # STRAIGHT is allowed (under 1e-7 m, the verifier's, for biarcs under half a metre), and
    # no more.
    missed = math.dist(current.position, tuple(point))
    if missed > max(END_TOLERANCE * max(1.0, math.sqrt(vv)), 2.0 * STRAIGHT * (a + b)) or \
            np.linalg.norm(np.array(current.axis(0)) - t1) > END_TOLERANCE * 1e3:
        return None
    return parts


def _arc(frame: Frame, before, after, tangent_length: float, bounds: CurvatureBounds):
    """(twist, (curvature, length)) of the arc from `frame`, whose x axis is `before`, turning
    to `after` over `tangent_length`: the twist (in (-pi/2, pi/2]) puts the bend in the frame's
    x-y plane, the curvature's sign picks the side. None when it turns by more than MAX_TURN
    or its curvature is out of bounds."""
    cosine = min(1.0, max(-1.0, float(before @ after)))
    theta = math.acos(cosine)
    if theta < STRAIGHT:
        return 0.0, (0.0, 2.0 * tangent_length)
    if theta > MAX_TURN:
        return None
    half = math.tan(theta / 2.0)
    curvature = half / tangent_length
    if not bounds.allows(curvature):
        return None
    bend = after - cosine * before
    twist = math.atan2(float(bend @ np.array(frame.axis(2))), float(bend @ np.array(frame.axis(1))))
    side = 1.0
    if twist > math.pi / 2.0:
        twist, side = twist - math.pi, -1.0
    elif twist <= -math.pi / 2.0:
        twist, side = twist + math.pi, -1.0
    return twist, (side * curvature, theta * tangent_length / half)
