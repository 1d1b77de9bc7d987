"""Exact motion primitives of seed section II.C, in closed form.

Every construction starts at a pose and returns either a `Leg` (consecutive constant-curvature
pieces) or a `NoSolution` with the reason. Arcs turn toward +y of the pose for positive curvature.
Internally each construction works in the pose's frame, mirrored so the target lies on the left
(y >= 0); `legs.mirrored_leg` maps the pieces back.

Names used in docstrings: k = curvature (1/m), r = 1/k radius (m), phi = heading change (rad).
"""

from __future__ import annotations

import math

from needle_planner.geometry.frames import Pose2D
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.primitives.legs import (
    EPS,
    MAX_RADIUS_RATIO,
    Leg,
    NoSolution,
    mirrored_leg,
    mirrored_local,
    turn_angle,
)


def chord_curvature(px: float, py: float) -> float:
    """Curvature (1/m) of the arc tangent to +x at the origin through (px, py >= 0) (MP III)."""
    return 2.0 * py / (px * px + py * py)


def arc_to_point(
    pose: Pose2D, point: tuple[float, float], bounds: CurvatureBounds
) -> Leg | NoSolution:
    """MP III: the single arc (or line) tangent to the pose that ends at `point`.

    The centre lies on the pose's normal and on the perpendicular bisector of the chord, so
    k = 2 sin(alpha) / d, length = d alpha / sin(alpha), alpha the chord's angle to the tangent.
    """
    px, py, side = mirrored_local(pose, point)
    d = math.hypot(px, py)
    if d == 0.0:
        return NoSolution("the point is at the pose")
    if py <= EPS * d:
        if px > 0.0:
            return mirrored_leg(pose, side, [(0.0, px)])
        return NoSolution("the point lies straight behind the pose")
    k = chord_curvature(px, py)
    if px < 0.0 and k * d * MAX_RADIUS_RATIO < 1.0:
        return NoSolution("the point lies so nearly behind the pose that the arc is a huge loop")
    if not bounds.allows(k):
        return NoSolution(f"the single arc needs |curvature| {k:.6g} 1/m, outside the bounds")
    alpha = math.atan2(py, px)
    return mirrored_leg(pose, side, [(k, 2.0 * alpha / k)])


def arc_line_turn(px: float, py: float, k: float) -> tuple[float, float] | None:
    """Heading change phi (rad) and line length (m) of arc k > 0 then line to (px, py).

    In the pose's frame, mirrored so the arc turns left around C = (0, r). Written without
    cancellation, so that nearly straight arcs (r of kilometres) stay exact: the line is
    sqrt(|P|^2 - 2 py r) long, and phi is the angle from C->start to C->P, less the angle
    atan(line / r) between C->tangent point and C->P.
    """
    r = 1.0 / k
    excess = px * px + py * py - 2.0 * py * r
    if excess < -EPS * (px * px + py * py):
        return None
    line = math.sqrt(max(excess, 0.0))
    return turn_angle(math.atan2(px, r - py) - math.atan2(line, r)), line


def arc_line_to_point(
    pose: Pose2D, point: tuple[float, float], curvature: float, side: int | None = None
) -> Leg | NoSolution:
    """MP IV: an arc of the given |curvature| (1/m) turning toward the point, then a line to it.

    The tangent from the point to the turning circle: with the centre C and d = |P - C|, the line
    is sqrt(d^2 - r^2) long. With the largest allowed curvature this is the modified MP II.
    `side` forces the turning direction (+1 left, -1 right); by default the point's side.
    """
    px, py, side = mirrored_local(pose, point, side)
    if math.hypot(px, py) == 0.0:
        return NoSolution("the point is at the pose")
    k = abs(curvature)
    if k == 0.0:
        if abs(py) <= EPS * px and px > 0.0:
            return mirrored_leg(pose, side, [(0.0, px)])
        return NoSolution("a straight line does not reach the point")
    solved = arc_line_turn(px, py, k)
    if solved is None:
        return NoSolution(f"the point lies inside the turning circle of radius {1 / k:.6g} m")
    phi, line = solved
    return mirrored_leg(pose, side, [(k, phi / k), (0.0, line)])


def line_arc_to_point(
    pose: Pose2D, point: tuple[float, float], curvature: float, side: int | None = None
) -> Leg | NoSolution:
    """A line then an arc of the given |curvature| (1/m) that ends at the point, turning < pi.

    The arc turns by phi with 1 - cos(phi) = k y, the line is x - y cot(phi / 2) long. `side`
    forces the turning direction (+1 left, -1 right); by default the point's side.
    """
    px, py, side = mirrored_local(pose, point, side)
    k = abs(curvature)
    # A point on the tangent line (to within EPS of its distance, as for the other primitives)
    # is reached by the line alone: no arc after it.
    if py <= EPS * math.hypot(px, py) or k == 0.0 or k * py > 2.0:
        return NoSolution("no line then arc of that curvature ends at the point")
    phi = 2.0 * math.asin(math.sqrt(k * py / 2.0))
    if phi == 0.0:
        return NoSolution("the arc's turn underflows: the point is on the tangent line")
    line = px - py / math.tan(phi / 2.0)
    if line < -EPS * math.hypot(px, py):
        return NoSolution("the arc would have to start behind the pose")
    return mirrored_leg(pose, side, [(0.0, max(line, 0.0)), (k, phi / k)])


def tangent_join(
    pose: Pose2D,
    point: tuple[float, float],
    heading: float,
    bounds: CurvatureBounds,
    side: int | None = None,
) -> Leg | NoSolution:
    """MP V: one arc and one line, in either order, from the pose to (point, heading).

    With phi the heading change (turning toward the point's side, 0 < phi < 2 pi), arc then
    line solves the linear system P = r (sin phi, 1 - cos phi) + l (cos phi, sin phi); line
    then arc solves P = (l + r sin phi, r (1 - cos phi)). A solution needs r > 0, l >= 0 and
    1/r within the bounds; at most one of the two orders has one. `side` forces the turning
    direction (+1 left, -1 right); by default the point's side.
    """
    px, py, side = mirrored_local(pose, point, side)
    scale = math.hypot(px, py)
    if scale == 0.0:
        return NoSolution("the point is at the pose")
    phi = turn_angle(side * (heading - pose.heading))
    if phi == 0.0:
        if abs(py) <= EPS * scale and px > 0.0:
            return mirrored_leg(pose, side, [(0.0, px)])
        return NoSolution("a heading parallel to the pose needs the point straight ahead")
    # Radii beyond MAX_RADIUS_RATIO times the distance are loops of no use whose rounding
    # (1e-16 of the radius) would show at the point.
    largest = MAX_RADIUS_RATIO * scale
    r1, line1, r2, line2 = tangent_join_solutions(
        px, py, math.sin(phi), math.cos(phi), 2.0 * math.sin(phi / 2.0) ** 2)
    if 0.0 < r1 < largest and line1 >= -EPS * scale and bounds.allows(1.0 / r1):
        return mirrored_leg(pose, side, [(1.0 / r1, phi * r1), (0.0, max(line1, 0.0))])
    if 0.0 < r2 < largest and line2 >= -EPS * scale and bounds.allows(1.0 / r2):
        return mirrored_leg(pose, side, [(0.0, max(line2, 0.0)), (1.0 / r2, phi * r2)])
    return NoSolution("no arc within the curvature bounds joins the two tangents")


def tangent_join_solutions(px, py, sin_phi, cos_phi, one_minus_cos):
    """MP V's two linear systems solved (tangent_join's docstring), unchecked: (radius, line)
    of arc then line and of line then arc, for the mirrored point (px, py) and a turn phi in
    (0, 2 pi) given by its sine, cosine and 1 - cos (computed as 2 sin^2(phi / 2), without
    cancellation). Floats, or numpy arrays for the optimal mode's grid (where a zero turn
    gives inf or NaN, which its checks reject)."""
    r1 = (px * sin_phi - py * cos_phi) / one_minus_cos
    line1 = (py * sin_phi - px * one_minus_cos) / one_minus_cos
    r2 = py / one_minus_cos
    return r1, line1, r2, px - r2 * sin_phi


def turn_away_and_back(
    pose: Pose2D, point: tuple[float, float], curvature: float
) -> Leg | NoSolution:
    """Two arcs of the given |curvature| (1/m): away from the point's side, then toward it.

    Reaches a point inside the turning circle on its own side, which no arc + line can reach
    without a loop. The second circle's centre is r from the point and 2r from the first
    circle's centre (a circle-circle intersection); the shorter of the two is returned.
    """
    px, py, side = mirrored_local(pose, point)
    k = abs(curvature)
    if k == 0.0:
        return NoSolution("two arcs need a non-zero curvature")
    r = 1.0 / k
    # First circle turns right (centre below), the second turns left through the point.
    cx, cy = 0.0, -r
    vx, vy = px - cx, py - cy
    d = math.hypot(vx, vy)
    if not r * (1.0 - EPS) <= d <= 3.0 * r:
        return NoSolution("the point is not reachable by two arcs of that curvature")
    along = (3.0 * r * r + d * d) / (2.0 * d)
    across = math.sqrt(max(4.0 * r * r - along * along, 0.0))
    turns = []
    for sign in (1.0, -1.0):
        c2x = cx + (along * vx - sign * across * vy) / d
        c2y = cy + (along * vy + sign * across * vx) / d
        tx, ty = (cx + c2x) / 2.0, (cy + c2y) / 2.0
        first = turn_angle(math.pi / 2.0 - math.atan2(ty - cy, tx - cx))
        second = turn_angle(math.atan2(py - c2y, px - c2x) - math.atan2(ty - c2y, tx - c2x))
        turns.append((first + second, first, second))
    _, first, second = min(turns)
    return mirrored_leg(pose, side, [(-k, first * r), (k, second * r)])


def arc_through_points(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]
) -> tuple[float, float, float] | NoSolution:
    """MP VI: the circle through three points, as (centre x, centre y, signed curvature 1/m).

    The curvature is positive when a -> b -> c runs counter-clockwise, 0 never (collinear points
    have no circle).
    """
    (ax, ay), (bx, by), (cx, cy) = a, b, c
    cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    sides = (math.dist(a, b), math.dist(b, c), math.dist(a, c))
    scale = max(sides)
    # Two points closer than 1e-6 of the spread leave the circle ill-conditioned.
    if scale == 0.0 or min(sides) < 1e-6 * scale or abs(cross) <= EPS * scale * scale:
        return NoSolution("the three points are collinear or (nearly) coincide")
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / (2.0 * cross)
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / (2.0 * cross)
    radius = math.dist((ux, uy), a)
    return ux, uy, math.copysign(1.0 / radius, cross)
