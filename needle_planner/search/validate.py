"""Checks of a request's values before anything is planned; InputError names the first bad one."""

from __future__ import annotations

import math

from needle_planner.collision.checker import keeps_margin
from needle_planner.model.plan import MODES, InputError, PlanRequest

# Two waypoints closer than this (m) are taken as the same point: 1 um is far below the
# needle's positioning accuracy and far above rounding.
COINCIDENT = 1e-6


def validate_request(request: PlanRequest) -> None:
    """Raise InputError naming the first bad value of the request."""
    if not (math.isfinite(request.min_radius) and request.min_radius > 0.0):
        raise InputError(
            f"needle.min_radius: must be a positive length in m, got {request.min_radius}"
        )
    if not (math.isfinite(request.margin) and request.margin >= 0.0):
        raise InputError(f"margin: must be a non-negative length in m, got {request.margin}")
    if request.mode not in MODES:
        raise InputError(f"mode: expected one of {', '.join(MODES)}, got {request.mode!r}")
    for key, vector in (
        ("entry.position", request.entry_position),
        ("entry.direction", request.entry_direction),
    ):
        if not all(math.isfinite(c) for c in vector):
            raise InputError(f"{key}: not finite: {list(vector)}")
    if math.hypot(*request.entry_direction) == 0.0:
        raise InputError("entry.direction: the zero vector has no direction")
    if not request.waypoints:
        raise InputError("waypoints: the list is empty; a plan needs at least one waypoint")
    previous = request.entry_position
    for i, point in enumerate(request.waypoints):
        if not all(math.isfinite(c) for c in point):
            raise InputError(f"waypoints[{i}]: not finite: {list(point)}")
        if math.dist(point, previous) < COINCIDENT:
            what = "the entry position" if i == 0 else f"waypoints[{i - 1}]"
            raise InputError(f"waypoints[{i}]: coincides with {what}")
        previous = point
    planar = request.dimensions == 2
    if planar and any(p[2] != 0.0 for p in (request.entry_position, *request.waypoints)):
        raise InputError("waypoints: z != 0 in a 2D scenario")
    if planar and request.entry_direction[2] != 0.0:
        raise InputError("entry.direction: z != 0 in a 2D scenario")
    for j, vertices in enumerate(request.obstacles):
        if not vertices:
            raise InputError(f"obstacles[{j}].vertices: empty; an obstacle needs a vertex")
        for k, vertex in enumerate(vertices):
            if not all(math.isfinite(c) for c in vertex):
                raise InputError(f"obstacles[{j}].vertices[{k}]: not finite: {list(vertex)}")
            if planar and vertex[2] != 0.0:
                raise InputError(f"obstacles[{j}].vertices[{k}]: z != 0 in a 2D scenario")


def check_clear_of_obstacles(request: PlanRequest, shapes) -> None:
    """InputError naming the entry or the first waypoint closer than the margin to one of the
    request's `shapes` (collision.shape)."""
    named = [("entry.position", request.entry_position)] + [
        (f"waypoints[{i}]", p) for i, p in enumerate(request.waypoints)
    ]
    for name, point in named:
        for j, shape in enumerate(shapes):
            gap = shape.distance(point)
            if not keeps_margin(gap, request.margin):
                where = "inside" if gap == 0.0 else f"{gap * 1e3:.3f} mm from"
                raise InputError(
                    f"{name} lies {where} obstacles[{j}], closer than the margin "
                    f"{request.margin * 1e3:.3f} mm"
                )
