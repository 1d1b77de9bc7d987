"""Replanning during an insertion: what of the executing plan a new plan repeats, and which
waypoints the needle has passed by the take-over depth."""

from __future__ import annotations

import math
from dataclasses import replace

from needle_planner.geometry.frames import quaternion_to_matrix, rotate, unit_vector
from needle_planner.model.plan import InputError, PlanRequest, Segment
from needle_planner.primitives.legs import MIN_PIECE
from needle_planner.verify import POSITION_TOLERANCE, passage_depths


def passed_waypoints(executing, executed_waypoints, depth: float, request: PlanRequest) -> int:
    """How many waypoints the executing plan (its segments, made for `executed_waypoints`)
    passes by `depth` (m of insertion), checked against the new request; InputError naming
    what does not fit: a depth outside the plan, a changed entry, a passed waypoint that
    moved, nothing left to plan."""
    if not executing:
        raise InputError("executing plan: it has no segments to continue")
    total = sum(s.length for s in executing)
    if not (math.isfinite(depth) and 0.0 <= depth <= total + POSITION_TOLERANCE):
        raise InputError(
            f"depth: {depth} m is not within the executing plan (0 to {total:.6f} m)")
    first = executing[0]
    if math.dist(first.position, request.entry_position) > POSITION_TOLERANCE:
        raise InputError("entry.position: differs from the entry of the plan being executed")
    direction = unit_vector(request.entry_direction)
    tangent = rotate(quaternion_to_matrix(first.orientation), (1.0, 0.0, 0.0))
    if math.dist(direction, tangent) > 1e-7:
        raise InputError("entry.direction: differs from the entry of the plan being executed")
    depths = passage_depths(executing, executed_waypoints)
    passed = sum(1 for d in depths if d <= depth + POSITION_TOLERANCE)
    for j in range(passed):
        if j >= len(request.waypoints):
            break
        moved = math.dist(request.waypoints[j], executed_waypoints[j])
        if moved > POSITION_TOLERANCE:
            raise InputError(
                f"waypoints[{j}]: moved {moved * 1e3:.3f} mm after the needle passed it "
                f"(at {depths[j] * 1e3:.3f} mm of insertion)")
    if passed >= len(request.waypoints):
        raise InputError(
            f"waypoints: all {len(request.waypoints)} were passed by {depth * 1e3:.3f} mm of "
            "insertion; nothing is left to plan")
    return passed


def truncated(segments, depth: float) -> tuple[Segment, ...]:
    """The segments up to arc length `depth` (m), the one it falls in cut there."""
    kept, start = [], 0.0
    for segment in segments:
        if start + segment.length <= depth + MIN_PIECE:
            kept.append(segment)
        elif depth - start > MIN_PIECE:
            kept.append(replace(segment, length=depth - start))
            break
        else:
            break
        start += segment.length
    return tuple(kept)
