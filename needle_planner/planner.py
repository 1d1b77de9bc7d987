"""The 2D planner: validate a request, plan leg by leg with the look-ahead, verify, measure."""

from __future__ import annotations

import math
import time
from dataclasses import replace

from needle_planner.cost import CostWeights, curvature_changes, work
from needle_planner.force_model import ForceModel
from needle_planner.geometry import Pose2D, yaw_quaternion
from needle_planner.lookahead import choose_exit, end_path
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
    if request.obstacles:
        raise InputError("obstacles: obstacle avoidance is not supported by this planner version")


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
    (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
    pose = Pose2D(x, y, math.atan2(dy, dx))
    pieces: list[tuple[float, float]] = []
    segments: list[Segment] = []
    points = [(p[0], p[1]) for p in request.waypoints]
    for i, point in enumerate(points):
        previous = pieces[-1][0] if pieces else None
        if i + 1 < len(points):
            choice = choose_exit(pose, point, points[i + 1], bounds, model, weights, previous)
        else:
            choice = end_path(pose, point, bounds, model, weights, previous)
        if isinstance(choice, NoSolution):
            return failed(STATUS_INFEASIBLE, f"waypoints[{i}]: {choice.reason}", elapsed())
        for curvature, length in choice.leg.pieces:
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
    metrics = Metrics(
        length=sum(length for _, length in pieces),
        curvature_changes=curvature_changes([k for k, _ in pieces]),
        twists=0,
        work=work(pieces, model, weights.insertion_force),
        max_curvature=max(abs(k) for k, _ in pieces),
        min_clearance=None,
        planning_time_s=elapsed(),
    )
    return Plan(STATUS_OK, "", tuple(segments), metrics)
