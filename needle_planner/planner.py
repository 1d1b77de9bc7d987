"""The 2D planner: validate a request, plan leg by leg with the look-ahead, verify, measure."""

from __future__ import annotations

import math
import time
from dataclasses import replace

from needle_planner.avoidance import ObstacleField, VisibilityGraph, keeps_margin
from needle_planner.cost import CostWeights, curvature_changes, work
from needle_planner.force_model import ForceModel
from needle_planner.geometry import Pose2D, yaw_quaternion
from needle_planner.lookahead import choose_exit, end_path
from needle_planner.obstacles import Obstacle, convex_hull, point_distance
from needle_planner.plan import (
    STATUS_INFEASIBLE,
    STATUS_INVALID_INPUT,
    STATUS_OK,
    CurvatureBounds,
    InputError,
    Metrics,
    Plan,
    PlanRequest,
    Segment,
    failed,
)
from needle_planner.primitives import NoSolution
from needle_planner.verify import verify_plan

# Two waypoints closer than this (m) are taken as the same point: 1 um is far below the
# needle's positioning accuracy and far above rounding.
COINCIDENT = 1e-6


def curvature_bounds(request: PlanRequest, model: ForceModel) -> CurvatureBounds:
    """The needle's 1/min_radius and the calibrated curvature range together (1/m)."""
    return CurvatureBounds(model.curvature_min, min(1.0 / request.min_radius, model.curvature_max))


def validate_request(request: PlanRequest) -> None:
    """Raise InputError naming the first bad value of the request."""
    if not (math.isfinite(request.min_radius) and request.min_radius > 0.0):
        raise InputError(
            f"needle.min_radius: must be a positive length in m, got {request.min_radius}"
        )
    if not (math.isfinite(request.margin) and request.margin >= 0.0):
        raise InputError(f"margin: must be a non-negative length in m, got {request.margin}")
    if request.mode != "lookahead":
        raise InputError(f"mode: {request.mode!r} is not available in this planner version")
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
    if (
        request.dimensions == 3
        or any(p[2] != 0.0 for p in (request.entry_position, *request.waypoints))
        or request.entry_direction[2] != 0.0
    ):
        raise InputError(
            "waypoints: 3D scenarios (z != 0) are not supported by this planner version"
        )
    for j, vertices in enumerate(request.obstacles):
        if not vertices:
            raise InputError(f"obstacles[{j}].vertices: empty; an obstacle needs a vertex")
        for k, vertex in enumerate(vertices):
            if not all(math.isfinite(c) for c in vertex):
                raise InputError(f"obstacles[{j}].vertices[{k}]: not finite: {list(vertex)}")
            if vertex[2] != 0.0:
                raise InputError(f"obstacles[{j}].vertices[{k}]: z != 0 in a 2D scenario")


def obstacle_field(request: PlanRequest) -> tuple[ObstacleField, list[str]]:
    """The request's obstacles as convex hulls with the margin, and notes where a hull differs
    from the given vertices."""
    obstacles, notes = [], []
    for j, vertices in enumerate(request.obstacles):
        points = sorted({(v[0], v[1]) for v in vertices})
        hull = convex_hull(points)
        if len(hull) != len(points):
            notes.append(
                f"obstacles[{j}]: taken as the convex hull of its vertices "
                f"({len(points) - len(hull)} of {len(points)} lie inside it)"
            )
        obstacles.append(Obstacle(tuple(hull)))
    return ObstacleField(obstacles, request.margin), notes


def _check_clear_of_obstacles(request: PlanRequest, obstacles: ObstacleField) -> None:
    named = [("entry.position", request.entry_position)] + [
        (f"waypoints[{i}]", p) for i, p in enumerate(request.waypoints)
    ]
    for name, point in named:
        for j, obstacle in enumerate(obstacles.obstacles):
            distance = point_distance(obstacle, (point[0], point[1]))
            if not keeps_margin(distance, request.margin):
                where = "inside" if distance == 0.0 else f"{distance * 1e3:.3f} mm from"
                raise InputError(
                    f"{name} lies {where} obstacles[{j}], closer than the margin "
                    f"{request.margin * 1e3:.3f} mm"
                )


def plan_request(
    request: PlanRequest, model: ForceModel, weights: CostWeights | None = None
) -> Plan:
    """Plan a request; the plan is verified before it is returned, whatever its status."""
    weights = weights or CostWeights()
    started = time.perf_counter()

    def elapsed() -> float:
        return time.perf_counter() - started

    try:
        validate_request(request)
    except InputError as error:
        return failed(STATUS_INVALID_INPUT, str(error), elapsed())
    bounds = curvature_bounds(request, model)
    obstacles, notes = obstacle_field(request)
    try:
        _check_clear_of_obstacles(request, obstacles)
    except InputError as error:
        return failed(STATUS_INVALID_INPUT, str(error), elapsed())
    (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
    pose = Pose2D(x, y, math.atan2(dy, dx))
    pieces: list[tuple[float, float]] = []
    segments: list[Segment] = []
    points = [(p[0], p[1]) for p in request.waypoints]
    for i, point in enumerate(points):
        following = points[i + 1] if i + 1 < len(points) else None
        previous = pieces[-1][0] if pieces else None
        legs = _leg_around_obstacles(pose, point, following, obstacles, bounds, model, weights,
                                     previous)
        if isinstance(legs, NoSolution):
            return failed(STATUS_INFEASIBLE, f"waypoints[{i}]: {legs.reason}", elapsed())
        for curvature, length in (piece for leg in legs for piece in leg.pieces):
            if pieces and pieces[-1][0] == curvature:
                # One segment where a leg continues with the previous leg's curvature.
                pieces[-1] = (curvature, pieces[-1][1] + length)
                start = segments.pop()
                segments.append(replace(start, length=pieces[-1][1]))
            else:
                segments.append(
                    Segment((pose.x, pose.y, 0.0), yaw_quaternion(pose.heading), curvature, length)
                )
                pieces.append((curvature, length))
            pose = pose.advance(curvature, length)
    problems = verify_plan(segments, request, bounds)
    if problems:
        # A planner defect, never expected: refuse rather than publish an unverified plan.
        return failed(
            STATUS_INFEASIBLE, "plan failed verification: " + "; ".join(problems), elapsed()
        )
    start = Pose2D(x, y, math.atan2(dy, dx))
    clearance = obstacles.clearance(start, pieces)[0] if obstacles.obstacles else None
    metrics = Metrics(
        length=sum(length for _, length in pieces),
        curvature_changes=curvature_changes([k for k, _ in pieces]),
        twists=0,
        work=work(pieces, model, weights.insertion_force),
        max_curvature=max(abs(k) for k, _ in pieces),
        min_clearance=clearance,
        planning_time_s=elapsed(),
    )
    return Plan(STATUS_OK, "; ".join(notes), tuple(segments), metrics)


# Alternatives tried per leg: corner routes (cheapest first) at growing offsets (m, added to
# the margin) that leave the curved path more room to round a corner.
ROUTES_PER_OFFSET = 6
EXTRA_OFFSETS = (0.0, 0.001, 0.003)


def _leg_through(pose, route, following, bounds, model, weights, previous):
    """Legs through the route's points (corners, then the waypoint), looking ahead each time."""
    legs = []
    for j, point in enumerate(route):
        after = route[j + 1] if j + 1 < len(route) else following
        if after is None:
            choice = end_path(pose, point, bounds, model, weights, previous)
        else:
            choice = choose_exit(pose, point, after, bounds, model, weights, previous)
        if isinstance(choice, NoSolution):
            return choice
        legs.append(choice.leg)
        pose = choice.leg.end
        previous = choice.leg.pieces[-1][0] if choice.leg.pieces else previous
    return legs


def _leg_around_obstacles(pose, goal, following, obstacles, bounds, model, weights, previous):
    """The leg to `goal`: direct if its curved path keeps the margin, else through the
    visibility graph's corner routes, next-best after next-best, until one keeps it."""
    direct = _leg_through(pose, [goal], following, bounds, model, weights, previous)
    if not obstacles.obstacles or isinstance(direct, NoSolution):
        return direct
    if _clear(pose, direct, obstacles):
        return direct
    tried = 0
    # Corners of the obstacles around the leg: a detour further out than the leg is long, or
    # than two turning circles, would not be taken.
    reach = max(math.dist((pose.x, pose.y), goal), 2.0 / bounds.arc_max)
    for extra in EXTRA_OFFSETS:
        graph = VisibilityGraph(obstacles, (pose.x, pose.y), goal, extra, reach)
        for route in graph.routes(weights, ROUTES_PER_OFFSET):
            tried += 1
            legs = _leg_through(pose, route[1:], following, bounds, model, weights, previous)
            if not isinstance(legs, NoSolution) and _clear(pose, legs, obstacles):
                return legs
    return NoSolution(
        f"no collision-free leg found to it ({tried} corner routes around the obstacles tried)"
    )


def _clear(pose, legs, obstacles) -> bool:
    pieces = [piece for leg in legs for piece in leg.pieces]
    return keeps_margin(obstacles.clearance(pose, pieces)[0], obstacles.margin)
