"""Independent checks of a plan, used before the planner publishes and before the driver executes.

It shares no code with the planner's constructions (which chain planar poses): it evaluates every
segment from the formula of ARCHITECTURE.md with 3D rotation matrices and checks

- finite values, positive lengths, unit orientations;
- the first segment starts at the entry pose, pointing along the entry direction;
- position and tangent continuity at every joint, orientations consistent with the twists;
- every waypoint passed, in order, and the plan ends at the last one;
- every |curvature| within the needle's bound and the calibrated range;
- in 2D: every segment in the xy plane with zero twist;
- at least the margin from every obstacle: in 2D the exact distance between each line or arc and
  each obstacle's convex hull; in 3D the distance to each convex polyhedron bounded from below
  by branch and bound along the segment (exact point distances, the path's unit speed bounding
  the rest), refined until it proves the margin kept or broken.
"""

from __future__ import annotations

import functools
import heapq
import math

from needle_planner.collision.polygon import Polygon, convex_hull, piece_distance
from needle_planner.collision.polyhedron import point_distance_3d, polyhedron_hull
from needle_planner.geometry.frames import (
    Matrix,
    Pose2D,
    entry_frame,
    matmul,
    quaternion_to_matrix,
    rot_x,
    rotate,
)
from needle_planner.geometry.segments import segment_end, segment_point
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.model.plan import PlanRequest, Segment

POSITION_TOLERANCE = 1e-7  # m
ANGLE_TOLERANCE = 1e-7  # rad


class VerificationError(ValueError):
    """A plan that fails verification; `problems` lists every failed check."""

    def __init__(self, problems: list[str]):
        super().__init__("; ".join(problems))
        self.problems = problems


def _rotation_angle(a: Matrix, b: Matrix) -> float:
    """Angle (rad) of the rotation taking a to b."""
    trace = sum(a[k][i] * b[k][i] for i in range(3) for k in range(3))
    return math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0)))


def closest_arc_length(segment: Segment, point, s_from: float = 0.0) -> tuple[float, float]:
    """(distance m, arc length m) of the segment's point in [s_from, length] nearest `point`."""
    rotation = quaternion_to_matrix(segment.orientation)
    rel = [p - q for p, q in zip(point, segment.position, strict=True)]
    local = [sum(rotation[k][i] * rel[k] for k in range(3)) for i in range(3)]
    k = segment.curvature
    candidates = [s_from, segment.length]
    if k == 0.0:
        candidates.append(local[0])
    else:
        # Angle of the point about the circle's centre (0, 1/k), in the direction of travel.
        theta = math.atan2(local[0] * k, -(local[1] - 1.0 / k) * k)
        period = 2.0 * math.pi / abs(k)
        candidates.append((theta / k) % period)
    best = None
    for s in candidates:
        if s_from <= s <= segment.length:
            distance = math.dist(segment_point(segment, s), point)
            if best is None or distance < best[0]:
                best = (distance, s)
    return best


def passage_depths(segments, waypoints) -> list[float]:
    """Arc length (m from the plan's start) where the plan passes each waypoint, in order, to
    within POSITION_TOLERANCE; the list stops at the first waypoint it does not pass."""
    depths: list[float] = []
    index, s_from, start = 0, 0.0, 0.0  # start: arc length where segments[index] begins
    for waypoint in waypoints:
        while index < len(segments):
            distance, s = closest_arc_length(segments[index], waypoint, s_from)
            if distance <= POSITION_TOLERANCE:
                s_from = s
                depths.append(start + s)
                break
            start += segments[index].length
            index, s_from = index + 1, 0.0
        else:
            break
    return depths


def _is_unit(q) -> bool:
    return abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= 1e-9


def verify_plan(
    segments: tuple[Segment, ...] | list[Segment],
    request: PlanRequest,
    bounds: CurvatureBounds,
) -> list[str]:
    """Every failed check of the plan against its request, as messages; empty when it passes."""
    problems: list[str] = []
    if not segments:
        return ["the plan has no segments"]
    for i, seg in enumerate(segments):
        values = (*seg.position, *seg.orientation, seg.curvature, seg.length, seg.twist)
        if not all(math.isfinite(v) for v in values):
            problems.append(f"segment {i}: non-finite value")
        elif seg.length <= 0.0:
            problems.append(f"segment {i}: length {seg.length} m is not positive")
        elif not _is_unit(seg.orientation):
            problems.append(f"segment {i}: orientation is not a unit quaternion")
    if problems:
        return problems

    first = segments[0]
    if math.dist(first.position, request.entry_position) > POSITION_TOLERANCE:
        problems.append("segment 0 does not start at the entry position")
    norm = math.sqrt(sum(c * c for c in request.entry_direction))
    direction = [c / norm for c in request.entry_direction]
    tangent = rotate(quaternion_to_matrix(first.orientation), (1.0, 0.0, 0.0))
    dot = sum(a * b for a, b in zip(direction, tangent, strict=True))
    if math.acos(max(-1.0, min(1.0, dot))) > ANGLE_TOLERANCE:
        problems.append("segment 0 does not point along the entry direction")
    else:
        expected = matmul(entry_frame(request.entry_direction), rot_x(first.twist))
        angle = _rotation_angle(expected, quaternion_to_matrix(first.orientation))
        if angle > ANGLE_TOLERANCE:
            problems.append(
                f"segment 0: orientation differs by {angle:.3g} rad from the entry frame and "
                "its twist"
            )

    needle_max = 1.0 / request.min_radius
    for i, seg in enumerate(segments):
        k = abs(seg.curvature)
        if k > needle_max * (1.0 + 1e-9):
            problems.append(f"segment {i}: |curvature| {k:.6g} 1/m exceeds 1/min_radius")
        elif not bounds.allows(k):
            problems.append(f"segment {i}: |curvature| {k:.6g} 1/m outside the calibrated range")
        if request.dimensions == 2:
            x, y, z, w = seg.orientation
            if abs(seg.position[2]) > POSITION_TOLERANCE or abs(x) > 1e-9 or abs(y) > 1e-9:
                problems.append(f"segment {i}: leaves the xy plane of a 2D plan")
            if seg.twist != 0.0:
                problems.append(f"segment {i}: twist in a 2D plan")

    for i in range(1, len(segments)):
        end_position, end_rotation = segment_end(segments[i - 1])
        seg = segments[i]
        if math.dist(end_position, seg.position) > POSITION_TOLERANCE:
            problems.append(
                f"joint {i}: position gap of {math.dist(end_position, seg.position):.3g} m"
            )
        expected = matmul(end_rotation, rot_x(seg.twist))
        angle = _rotation_angle(expected, quaternion_to_matrix(seg.orientation))
        if angle > ANGLE_TOLERANCE:
            problems.append(f"joint {i}: orientation differs by {angle:.3g} rad from the twist")

    if request.obstacles and not problems:
        problems += _clearance_problems(segments, request)

    depths = passage_depths(segments, request.waypoints)
    if len(depths) < len(request.waypoints):
        problems.append(f"waypoint {len(depths)} is not passed (in order)")
    if request.waypoints:
        end_position, _ = segment_end(segments[-1])
        if math.dist(end_position, request.waypoints[-1]) > POSITION_TOLERANCE:
            problems.append("the plan does not end at the last waypoint")
    return problems


def _near_pairs(segments, request: PlanRequest, cutoff):
    """(segment index, obstacle index, distance function) of every pair that may be closer than
    `cutoff(best so far)` (m). The function gives (lower, upper) bounds of the pair's distance
    within a tolerance (m): exact in 2D (equal bounds); in 3D certified by branch and bound.

    Every point of an obstacle lies within its spread of its vertices' mean, so a segment whose
    nearest point to the mean is further than the spread plus the cutoff is skipped."""
    key = tuple(tuple(tuple(v) for v in vertices) for vertices in request.obstacles)
    obstacles, spread = _shapes(key, request.dimensions)
    for i, seg in enumerate(segments):
        for j, obstacle in enumerate(obstacles):
            mean, radius = spread[j]
            if closest_arc_length(seg, mean)[0] - radius > cutoff():
                continue  # the segment's nearest point to the mean is further than the cutoff
            if request.dimensions == 2:
                x, y, z, w = seg.orientation
                start = Pose2D(seg.position[0], seg.position[1], 2.0 * math.atan2(z, w))
                distance = piece_distance(obstacle, start, seg.curvature, seg.length)
                yield i, j, lambda tol, ceiling, d=distance: (d, d)
            else:
                yield i, j, lambda tol, ceiling, seg=seg, o=obstacle: _certified_min(
                    lambda s: point_distance_3d(o, segment_point(seg, s)), seg.length, tol,
                    ceiling
                )


@functools.lru_cache(maxsize=8)
def _shapes(obstacles, dimensions: int):
    """(hulls, (vertex mean, spread) per hull) of a request's obstacles: polygons in 2D,
    polyhedra in 3D; kept for the few latest requests, since verifying a plan and measuring its
    clearance both need them."""
    if dimensions == 2:
        hulls = [Polygon(tuple(convex_hull(sorted({(v[0], v[1]) for v in vertices}))))
                 for vertices in obstacles]
        points = [[(*p, 0.0) for p in o.vertices] for o in hulls]
    else:
        hulls = [polyhedron_hull(vertices) for vertices in obstacles]
        points = [o.vertices for o in hulls]
    spread = []
    for vertices in points:
        mean = tuple(sum(p[i] for p in vertices) / len(vertices) for i in range(3))
        spread.append((mean, max(math.dist(mean, p) for p in vertices)))
    return hulls, spread


def _certified_min(f, length: float, tol: float, ceiling: float) -> tuple[float, float]:
    """(lower, upper) bounds of min(least value of f on [0, length], ceiling), upper - lower
    <= tol (m), for f 1-Lipschitz in the arc length (a distance along a unit-speed path): branch
    and bound, an interval's value at its middle less its half-length being a lower bound on it.
    Intervals that cannot go below `ceiling` are dropped, so a ceiling proves a bound fast."""
    best = min(f(0.0), f(length), f(length / 2.0))
    heap = [(best - length / 2.0, 0.0, length)] if length > 0.0 else []
    lower, evaluations = math.inf, 0
    while heap:
        bound, a, b = heapq.heappop(heap)
        if bound >= min(best, ceiling) - tol:
            lower = min(lower, bound)
            break
        m = (a + b) / 2.0
        for lo, hi in ((a, m), (m, b)):
            value = f((lo + hi) / 2.0)
            evaluations += 1
            best = min(best, value)
            child = value - (hi - lo) / 2.0
            if child < min(best, ceiling) - tol and evaluations < MAX_EVALUATIONS:
                heapq.heappush(heap, (child, lo, hi))
            else:
                lower = min(lower, child)
    lower = min([lower, best] + [bound for bound, _, _ in heap])
    return max(0.0, min(lower, ceiling)), best


# Branch and bound gives up refining a segment's clearance after this many evaluations.
MAX_EVALUATIONS = 20000
# Tolerance (m) of the plan's 3D clearance metric: the least distance found, at most this above
# the true least distance (proven by the bound).
METRIC_TOLERANCE = 1e-5


def plan_clearance(segments, request: PlanRequest) -> float | None:
    """The plan's least distance (m) from any obstacle (within METRIC_TOLERANCE in 3D); None
    without obstacles."""
    if not request.obstacles:
        return None
    best = [math.inf]
    for _, _, distance in _near_pairs(segments, request, lambda: best[0]):
        best[0] = min(best[0], distance(METRIC_TOLERANCE, best[0])[1])
    return best[0]


def _clearance_problems(segments, request: PlanRequest) -> list[str]:
    limit = request.margin * (1.0 - 1e-9)
    problems = []
    for i, j, distance in _near_pairs(segments, request, lambda: 2.0 * request.margin + 1e-9):
        # Bounded up to the margin only: below it is what matters.
        lower, upper = distance(0.0, limit)
        if lower > 0.0 and lower >= limit:
            continue
        problems.append(
            f"segment {i}: collides with obstacles[{j}]" if upper <= 0.0 else
            f"segment {i}: {upper * 1e3:.4f} mm from obstacles[{j}], inside the margin of "
            f"{request.margin * 1e3:.4f} mm" if upper < limit else
            f"segment {i}: clearance from obstacles[{j}] not proven to keep the margin of "
            f"{request.margin * 1e3:.4f} mm (at least {lower * 1e3:.6f} mm)"
        )
    return problems
