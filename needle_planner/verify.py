"""Independent checks of a plan, used before the planner publishes and before the driver executes.

It shares no code with the planner's constructions (which chain planar poses): it evaluates every
segment from the formula of ARCHITECTURE.md with 3D rotation matrices and checks

- finite values, positive lengths, unit orientations;
- the first segment starts at the entry pose, pointing along the entry direction;
- position and tangent continuity at every joint, orientations consistent with the twists;
- every waypoint passed, in order, and the plan ends at the last one;
- every |curvature| within the needle's bound and the calibrated range;
- in 2D: every segment in the xy plane with zero twist, and at least the margin from every
  obstacle (exact distance between each line or arc and each obstacle's convex hull).
"""

from __future__ import annotations

import math

from needle_planner.geometry import (
    Matrix,
    Pose2D,
    matmul,
    quaternion_to_matrix,
    rot_x,
    rotate,
    segment_end,
    segment_point,
)
from needle_planner.obstacles import Obstacle, convex_hull, piece_distance
from needle_planner.plan import CurvatureBounds, PlanRequest, Segment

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

    if request.dimensions == 2 and request.obstacles and not problems:
        problems += _clearance_problems(segments, request)

    index, s_from = 0, 0.0
    for j, waypoint in enumerate(request.waypoints):
        while index < len(segments):
            distance, s = closest_arc_length(segments[index], waypoint, s_from)
            if distance <= POSITION_TOLERANCE:
                s_from = s
                break
            index, s_from = index + 1, 0.0
        else:
            problems.append(f"waypoint {j} is not passed (in order)")
            break
    if request.waypoints:
        end_position, _ = segment_end(segments[-1])
        if math.dist(end_position, request.waypoints[-1]) > POSITION_TOLERANCE:
            problems.append("the plan does not end at the last waypoint")
    return problems


def _clearance_problems(segments, request: PlanRequest) -> list[str]:
    hulls = [
        Obstacle(tuple(convex_hull(sorted({(v[0], v[1]) for v in vertices}))))
        for vertices in request.obstacles
    ]
    # Every point of a segment lies within length / 2 of its middle (arc length bounds the
    # chord), and every point of a hull within `spread` of its vertices' mean: a hull further
    # than both from the middle, plus the margin, cannot be too close.
    spread = []
    for hull in hulls:
        n = len(hull.vertices)
        mean = (sum(p[0] for p in hull.vertices) / n, sum(p[1] for p in hull.vertices) / n)
        spread.append((mean, max(math.dist(mean, p) for p in hull.vertices)))
    problems = []
    for i, seg in enumerate(segments):
        x, y, z, w = seg.orientation
        start = Pose2D(seg.position[0], seg.position[1], 2.0 * math.atan2(z, w))
        middle = start.advance(seg.curvature, seg.length / 2.0)
        for j, hull in enumerate(hulls):
            mean, radius = spread[j]
            gap = math.dist(mean, (middle.x, middle.y)) - radius - seg.length / 2.0
            if gap > 2.0 * request.margin + 1e-9:
                continue
            distance = piece_distance(hull, start, seg.curvature, seg.length)
            if distance <= 0.0 or distance < request.margin * (1.0 - 1e-9):
                problems.append(
                    f"segment {i}: {distance * 1e3:.4f} mm from obstacles[{j}], inside the "
                    f"margin of {request.margin * 1e3:.4f} mm" if distance > 0.0 else
                    f"segment {i}: collides with obstacles[{j}]"
                )
    return problems
