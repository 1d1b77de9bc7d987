"""Checks of a request's values before anything is planned; InputError names the first bad one.

Besides finite numbers and distinct waypoints, a request must keep within its RequestLimits
(model.limits): its size, a workspace about the entry, a waypoint polyline no longer than the
longest plan. The sizes are checked before any value is looked at, so an oversized request costs
no more than its length to refuse; every coordinate bounded, no arithmetic of the planner or the
verifier overflows or underflows.
"""

from __future__ import annotations

import math

from needle_planner.collision.checker import TOUCHING, keeps_margin
from needle_planner.geometry.frames import quaternion_to_matrix, rotate, unit_vector
from needle_planner.model.force_model import LEAST_CURVATURE
from needle_planner.model.limits import RequestLimits
from needle_planner.model.plan import MODES, InputError, PlanRequest, polyline_length

# Two waypoints closer than this (m) are taken as the same point: 1 um is far below the
# needle's positioning accuracy and far above rounding.
COINCIDENT = 1e-6
# The entry lies within this (m) of the frame's origin: coordinates keep a resolution of 1e-13 m
# there, far below the verifier's tolerance (1e-7 m).
FRAME_RADIUS = 1000.0


def validate_request(request: PlanRequest, limits: RequestLimits | None = None) -> None:
    """Raise InputError naming the first bad value of the request, or the first it asks beyond
    `limits` (None: the defaults)."""
    limits = limits or RequestLimits()
    _check_sizes(request, limits)
    if not (math.isfinite(request.min_radius) and 0.0 < request.min_radius):
        raise InputError(
            f"needle.min_radius: must be a positive length in m, got {request.min_radius}"
        )
    if request.min_radius > 1.0 / LEAST_CURVATURE:
        raise InputError(
            f"needle.min_radius: {request.min_radius:.6g} m is beyond "
            f"{1.0 / LEAST_CURVATURE:g} m, the largest bending radius the planner works with"
        )
    if not (math.isfinite(request.margin) and request.margin >= 0.0):
        raise InputError(f"margin: must be a non-negative length in m, got {request.margin}")
    if request.margin >= limits.workspace_radius:
        raise InputError(f"margin: {request.margin:.6g} m is not below the workspace radius "
                         f"{limits.workspace_radius:.3f} m")
    if request.mode not in MODES:
        raise InputError(f"mode: expected one of {', '.join(MODES)}, got {request.mode!r}")
    for key, vector in (
        ("entry.position", request.entry_position),
        ("entry.direction", request.entry_direction),
    ):
        if not all(math.isfinite(c) for c in vector):
            raise InputError(f"{key}: not finite: {_shown(vector)}")
    if math.hypot(*request.entry_position) > FRAME_RADIUS:
        raise InputError(f"entry.position: {_metres(math.hypot(*request.entry_position))} m "
                         f"from the frame's origin, beyond {FRAME_RADIUS:g} m")
    # Any other finite vector has a direction: geometry.frames.unit_vector, which the planner
    # and the verifier use, finds it without overflow or underflow.
    if not any(request.entry_direction):
        raise InputError("entry.direction: the zero vector has no direction")
    if request.entry_orientation is not None:
        _check_entry_orientation(request)
    previous = request.entry_position
    for i, point in enumerate(request.waypoints):
        key = f"waypoints[{i}]"
        _check_in_workspace(key, point, request, limits)
        if math.dist(point, previous) < COINCIDENT:
            what = "the entry position" if i == 0 else f"waypoints[{i - 1}]"
            raise InputError(f"{key}: coincides with {what}")
        previous = point
    length = polyline_length(request)
    if length > limits.max_plan_length:
        raise InputError(f"waypoints: the path through them is at least {_metres(length)} m long, "
                         f"beyond max_plan_length {limits.max_plan_length:.3f} m")
    planar = request.dimensions == 2
    if planar and any(p[2] != 0.0 for p in (request.entry_position, *request.waypoints)):
        raise InputError("waypoints: z != 0 in a 2D scenario")
    if planar and request.entry_direction[2] != 0.0:
        raise InputError("entry.direction: z != 0 in a 2D scenario")
    for j, vertices in enumerate(request.obstacles):
        if not vertices:
            raise InputError(f"obstacles[{j}].vertices: empty; an obstacle needs a vertex")
        for k, vertex in enumerate(vertices):
            key = f"obstacles[{j}].vertices[{k}]"
            _check_in_workspace(key, vertex, request, limits)
            if planar and vertex[2] != 0.0:
                raise InputError(f"{key}: z != 0 in a 2D scenario")


# How far (rad) an entry orientation's x axis may lie from the entry direction, and (as a
# quaternion's norm) from a unit quaternion.
ORIENTATION_TOLERANCE = 1e-9


def _check_entry_orientation(request: PlanRequest) -> None:
    """InputError naming entry.orientation unless it is a finite unit quaternion of a 3D request
    whose x axis is the entry direction."""
    q = request.entry_orientation
    if request.dimensions != 3:
        raise InputError("entry.orientation: only a 3D request has one; a 2D request's frame is "
                         "its direction's")
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        raise InputError(f"entry.orientation: not 4 finite numbers: {_shown(q)}")
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > ORIENTATION_TOLERANCE:
        raise InputError(f"entry.orientation: not a unit quaternion (norm {norm:.9g})")
    axis = rotate(quaternion_to_matrix(q), (1.0, 0.0, 0.0))
    angle = 2.0 * math.asin(min(1.0, math.dist(axis, unit_vector(request.entry_direction)) / 2))
    if angle > ORIENTATION_TOLERANCE:
        raise InputError(f"entry.orientation: its x axis is {angle:.3g} rad from "
                         "entry.direction; a tip frame's x axis is the tangent")


def _check_sizes(request: PlanRequest, limits: RequestLimits) -> None:
    if not request.waypoints:
        raise InputError("waypoints: the list is empty; a plan needs at least one waypoint")
    problem = size_problem(len(request.waypoints), [len(v) for v in request.obstacles], limits)
    if problem:
        raise InputError(problem)


def size_problem(waypoints: int, vertices: list[int], limits: RequestLimits) -> str | None:
    """Which size of a request (its number of waypoints, each obstacle's number of vertices)
    is beyond `limits`, naming the field; None when none is. Counts only, so a caller can ask
    before it converts anything."""
    for key, count, most in (
        ("waypoints", waypoints, limits.max_waypoints),
        ("obstacles", len(vertices), limits.max_obstacles),
    ):
        if count > most:
            return f"{key}: {count} of them, beyond the limit of {most}"
    for j, count in enumerate(vertices):
        if count > limits.max_obstacle_vertices:
            return (f"obstacles[{j}].vertices: {count} of them, beyond the limit of "
                    f"{limits.max_obstacle_vertices}")
    return None


def _check_in_workspace(key: str, point, request: PlanRequest, limits: RequestLimits) -> None:
    """InputError naming `key` when `point` is not finite or lies beyond the workspace."""
    if not all(math.isfinite(c) for c in point):
        raise InputError(f"{key}: not finite: {_shown(point)}")
    distance = math.dist(point, request.entry_position)
    if not distance <= limits.workspace_radius:
        raise InputError(f"{key}: {_metres(distance)} m from the entry, beyond the workspace "
                         f"radius {limits.workspace_radius:.3f} m")


def _metres(length: float) -> str:
    """A length (m) for a message: to the mm, or to 4 digits when that would be long."""
    return f"{length:.3f}" if length < 1e6 else f"{length:.4g}"


def _shown(vector) -> str:
    """A vector for a message, each coordinate to 6 significant digits."""
    return "[" + ", ".join(f"{c:.6g}" for c in vector) + "]"


def check_clear_of_obstacles(request: PlanRequest, shapes) -> None:
    """InputError naming the entry or the first waypoint closer than the margin to one of the
    request's `shapes` (collision.shape)."""
    named = [("entry.position", request.entry_position)] + [
        (f"waypoints[{i}]", p) for i, p in enumerate(request.waypoints)
    ]
    for name, point in named:
        for j, shape in enumerate(shapes):
            centre, radius = shape.bounding_sphere
            if math.dist(point, centre) - radius > request.margin * (1.0 + 1e-9) + TOUCHING:
                continue  # the bounding sphere's lower bound of the distance keeps the margin
            gap = shape.distance(point)
            if not keeps_margin(gap, request.margin):
                where = "inside" if gap == 0.0 else f"{gap * 1e3:.3f} mm from"
                raise InputError(
                    f"{name} lies {where} obstacles[{j}], closer than the margin "
                    f"{request.margin * 1e3:.3f} mm"
                )
