"""The planner: validate a request, plan it in 2D or 3D, verify the plan, measure it.

`plan_request` plans from the entry; `plan_continuation` replans during an insertion, from
where the needle will be when the new plan takes over. Whatever the status, what comes back has
been checked: an ok plan passed the independent verifier (needle_planner.verify).

Modes (PlanRequest.mode): `lookahead` plans leg by leg; `optimal` improves the look-ahead's
plan with the whole-plan search (search.optimal in 2D, search.rollout in 3D) to its end;
`anytime`, the default, runs the same search but stops improving when its time budget
(ANYTIME_BUDGET unless given) is spent, counted from the look-ahead's answer, and returns the
best plan found by then: the plan takes the look-ahead's time (milliseconds; more where
obstacles stand in the way), the budget at most (and what the step in hand needs to finish),
then verification. Whatever the mode, the plan is never costlier than the look-ahead's.

Every request keeps within its RequestLimits (model.limits): one beyond them is invalid_input,
naming the field; a search still running at the planning time limit stops and the request is
infeasible ("planning time limit ..."), as is a plan longer than the longest allowed.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace

from needle_planner.collision.checker import PlanarChecker, SpatialChecker
from needle_planner.collision.shape import shapes_of
from needle_planner.geometry.frames import Frame, Pose2D, start_frame
from needle_planner.geometry.segments import segment_end
from needle_planner.model.bounds import curvature_bounds
from needle_planner.model.force_model import ForceModel
from needle_planner.model.limits import RequestLimits
from needle_planner.model.objective import CostWeights, Objective, curvature_changes
from needle_planner.model.plan import (
    STATUS_INFEASIBLE,
    STATUS_INVALID_INPUT,
    STATUS_OK,
    InputError,
    Metrics,
    Plan,
    PlanRequest,
    Segment,
    failed,
    polyline_length,
)
from needle_planner.primitives.legs import NoSolution
from needle_planner.search.context import PlanningContext
from needle_planner.search.continuation import passed_waypoints, truncated
from needle_planner.search.planar import plan_2d
from needle_planner.search.spatial import plan_3d
from needle_planner.search.validate import check_clear_of_obstacles, validate_request
from needle_planner.verify import plan_clearance, verify_plan

# s an anytime search may improve on the look-ahead's plan by default, by the request's
# dimensions: in 3D the program over exit tangents takes 60-90 ms on bench_detours' scenarios on
# a 2-core machine, and the rollout has the rest.
ANYTIME_BUDGET = {2: 0.05, 3: 0.15}


def plan_request(
    request: PlanRequest, model: ForceModel, weights: CostWeights | None = None,
    budget: float | None = None, limits: RequestLimits | None = None,
) -> Plan:
    """Plan a request; the plan is verified before it is returned, whatever its status.
    `budget`: s the anytime mode may improve on the look-ahead (None: ANYTIME_BUDGET);
    `limits`: what the request may ask (None: the defaults)."""
    plan = _plan(request, Objective(model, weights or CostWeights()), time.perf_counter(),
                 budget=budget, limits=limits or RequestLimits())
    return with_calibration(plan, model)


def plan_continuation(
    executing: tuple[Segment, ...],
    executed_waypoints,
    depth: float,
    request: PlanRequest,
    model: ForceModel,
    weights: CostWeights | None = None,
    budget: float | None = None,
    limits: RequestLimits | None = None,
) -> Plan:
    """Replan during an insertion: a plan for `request` that repeats the executing plan's
    segments up to `depth` (m of insertion: where the needle will be when the new plan takes
    over) and from the pose there passes the request's waypoints that the executing plan had
    not passed by then. The waypoints it had passed (of `executed_waypoints`) must stand
    unchanged at the head of the request's, and the entry must be the same; the plan's
    splice_depth is `depth`. Verified as a whole, like any plan."""
    started = time.perf_counter()
    limits = limits or RequestLimits()
    try:
        validate_request(request, limits)
        passed = passed_waypoints(executing, executed_waypoints, depth, request)
    except InputError as error:
        refused = failed(STATUS_INVALID_INPUT, str(error), time.perf_counter() - started)
        return with_calibration(refused, model)
    plan = with_calibration(_plan(request, Objective(model, weights or CostWeights()), started,
                                  truncated(executing, depth), passed, budget, limits), model)
    return replace(plan, splice_depth=depth) if plan.ok else plan


def with_calibration(plan: Plan, model: ForceModel) -> Plan:
    """The plan naming the calibration it was made with (Plan.calibration_id)."""
    return replace(plan, calibration_id=model.identity, calibration_source=model.source_line)


def _plan(request: PlanRequest, objective: Objective, started: float, prefix=(),
          passed: int = 0, budget: float | None = None,
          limits: RequestLimits | None = None) -> Plan:
    """The plan of a request from its entry, or after `prefix` (segments from the entry) through
    the waypoints from index `passed` on; verified, with its metrics."""

    def elapsed() -> float:
        return time.perf_counter() - started

    try:
        limits = limits or RequestLimits()
        validate_request(request, limits)
        shapes, notes = shapes_of(request)
        check_clear_of_obstacles(request, shapes)
    except InputError as error:
        return failed(STATUS_INVALID_INPUT, str(error), elapsed())
    bounds = curvature_bounds(request, objective.model)
    start, previous = _start_of(request, prefix)
    waypoints = request.waypoints[passed:]
    allowed = math.inf
    if request.mode == "anytime":
        allowed = ANYTIME_BUDGET[request.dimensions] if budget is None else budget
    deadline = started + limits.planning_time_limit
    if request.dimensions == 3:
        context = PlanningContext(bounds, objective,
                                  SpatialChecker(tuple(shapes), request.margin), allowed,
                                  deadline)
        search = plan_3d
    else:
        context = PlanningContext(bounds, objective,
                                  PlanarChecker.in_world(shapes, request.margin), allowed,
                                  deadline,
                                  limits.max_plan_length - sum(s.length for s in prefix))
        search = plan_2d
    segments = search(context, start, previous, waypoints, request.mode)
    if request.mode == "anytime" and not prefix and _loops(segments, request):
        # The budget ran out on a plan that still loops (a slow machine, a hard request): no
        # surgeon takes that for the time it saves. The search goes on, to the optimum or the
        # planning time limit, and the cheaper plan is kept. (Not during an insertion: there
        # the needle moves on, and replan_lead covers only the replan budget.)
        again = search(replace(context, budget=math.inf), start, previous, waypoints,
                       "anytime")
        if not isinstance(again, NoSolution) and \
                objective.segments_cost(again) < objective.segments_cost(segments):
            segments = again
    if time.perf_counter() > deadline:
        return failed(STATUS_INFEASIBLE, f"planning_time_limit of {limits.planning_time_limit:g}"
                      f" s reached before the {request.mode} search ended", elapsed())
    if isinstance(segments, NoSolution):
        reason = segments.reason
        reason = renumbered(reason, passed)
        return failed(STATUS_INFEASIBLE, reason, elapsed())
    segments = [*prefix, *segments]
    length = sum(s.length for s in segments)
    if length > limits.max_plan_length:
        return failed(STATUS_INFEASIBLE, f"the plan found is {length:.3f} m long, beyond "
                      f"max_plan_length {limits.max_plan_length:.3f} m", elapsed())
    problems = verify_plan(segments, request, bounds)
    if problems:
        # A planner defect, never expected: refuse rather than publish an unverified plan.
        return failed(
            STATUS_INFEASIBLE, "plan failed verification: " + "; ".join(problems), elapsed()
        )
    return Plan(STATUS_OK, "; ".join(notes), tuple(segments),
                plan_metrics(segments, request, objective, elapsed()))


def plan_metrics(segments, request: PlanRequest, objective: Objective,
                 planning_time_s: float, clearance=plan_clearance) -> Metrics:
    """What a verified plan of `request` measures; `clearance(segments, request)` its least
    clearance (m, None without obstacles)."""
    pieces = [(s.curvature, s.length) for s in segments]
    return Metrics(
        length=sum(length for _, length in pieces),
        curvature_changes=curvature_changes([k for k, _ in pieces]),
        twists=sum(1 for s in segments if s.twist != 0.0),
        work=objective.work(pieces),
        max_curvature=max(abs(k) for k, _ in pieces),
        min_clearance=clearance(segments, request),
        polyline_ratio=sum(length for _, length in pieces) / polyline_length(request),
        planning_time_s=planning_time_s,
    )


def renumbered(reason: str, passed: int) -> str:
    """A reason that names waypoints of a request without its first `passed` ones, naming them
    as the whole request does."""
    if not passed:
        return reason
    return re.sub(r"waypoints\[(\d+)\]", lambda m: f"waypoints[{int(m[1]) + passed}]", reason)


# An anytime plan longer than this times the waypoint polyline, with an arc that turns more
# than half a circle, goes on improving past its budget.
LOOP_RATIO = 1.5


def _loops(segments, request: PlanRequest) -> bool:
    """Whether a search's plan from the entry loops: an arc turning more than half a circle in
    a plan over LOOP_RATIO times the request's waypoint polyline (a plan near the curvature
    limit may be that long without looping). False for no plan."""
    if isinstance(segments, NoSolution):
        return False
    return sum(s.length for s in segments) > LOOP_RATIO * polyline_length(request) and any(
        abs(s.curvature * s.length) > math.pi for s in segments)


def _start_of(request: PlanRequest, prefix):
    """(pose, curvature of the last piece or None) to plan from: the entry, or the end of the
    prefix; a Pose2D in 2D, a Frame in 3D."""
    if not prefix:
        if request.dimensions == 3:
            return Frame.of(request.entry_position, start_frame(request.entry_direction,
                                                               request.entry_orientation)), None
        (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
        return Pose2D(x, y, math.atan2(dy, dx)), None
    position, rotation = segment_end(prefix[-1])
    if request.dimensions == 3:
        return Frame.of(position, rotation), prefix[-1].curvature
    return Pose2D(position[0], position[1], math.atan2(rotation[1][0], rotation[0][0])), \
        prefix[-1].curvature
