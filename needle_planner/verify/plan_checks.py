"""Independent checks of a plan, used before the planner publishes and before the driver executes.

It shares no code with the planner's constructions (which chain planar poses) nor with its
collision code: it evaluates every segment from the formula of ARCHITECTURE.md with 3D rotation
matrices and checks

- finite values, positive lengths, unit orientations;
- the first segment starts at the entry pose, pointing along the entry direction;
- position and tangent continuity at every joint, orientations consistent with the twists;
- every waypoint passed, in order, and the plan ends at the last one;
- every |curvature| within the needle's bound and the calibrated range;
- in 2D: every segment in the xy plane with zero twist;
- at least the margin from every obstacle (verify.clearance): in 2D the exact distance between
  each line or arc and each obstacle's convex hull; in 3D the distance to each convex
  polyhedron bounded from below by branch and bound along the segment (exact point distances,
  the path's unit speed bounding the rest), refined until it proves the margin kept or broken.
"""

from __future__ import annotations

import math

from needle_planner.geometry.frames import (
    Matrix,
    matmul,
    quaternion_to_matrix,
    rot_x,
    rotate,
    start_frame,
    unit_vector,
)
from needle_planner.geometry.segments import segment_end
from needle_planner.model.bounds import CurvatureBounds
from needle_planner.model.plan import PlanRequest, Segment
from needle_planner.verify.clearance import clearance_problems
from needle_planner.verify.nearest import closest_arc_length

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
        elif not math.isfinite(seg.curvature * seg.length):
            problems.append(f"segment {i}: its turn, curvature times length, is not finite")
        elif not _is_unit(seg.orientation):
            problems.append(f"segment {i}: orientation is not a unit quaternion")
    if problems:
        return problems

    first = segments[0]
    if math.dist(first.position, request.entry_position) > POSITION_TOLERANCE:
        problems.append("segment 0 does not start at the entry position")
    direction = unit_vector(request.entry_direction)
    tangent = rotate(quaternion_to_matrix(first.orientation), (1.0, 0.0, 0.0))
    dot = sum(a * b for a, b in zip(direction, tangent, strict=True))
    if math.acos(max(-1.0, min(1.0, dot))) > ANGLE_TOLERANCE:
        problems.append("segment 0 does not point along the entry direction")
    else:
        expected = matmul(start_frame(request.entry_direction, request.entry_orientation),
                          rot_x(first.twist))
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
        problems += clearance_problems(segments, request)

    depths = passage_depths(segments, request.waypoints)
    if len(depths) < len(request.waypoints):
        problems.append(f"waypoint {len(depths)} is not passed (in order)")
    if request.waypoints:
        end_position, _ = segment_end(segments[-1])
        if math.dist(end_position, request.waypoints[-1]) > POSITION_TOLERANCE:
            problems.append("the plan does not end at the last waypoint")
    return problems
