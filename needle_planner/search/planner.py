"""The 2D planner: validate a request, plan leg by leg with the look-ahead, verify, measure."""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace

from needle_planner.collision.checker import ObstacleField, VisibilityGraph, keeps_margin
from needle_planner.collision.polygon import Obstacle, convex_hull, point_distance
from needle_planner.collision.polyhedron import Polyhedron, point_distance_3d, polyhedron_hull
from needle_planner.geometry.frames import (
    TAU,
    Frame,
    Pose2D,
    entry_frame,
    quaternion_to_matrix,
    rotate,
    segment_end,
    yaw_quaternion,
)
from needle_planner.model.force_model import ForceModel
from needle_planner.model.objective import CostWeights, curvature_changes, pieces_cost, work
from needle_planner.model.plan import (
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
from needle_planner.primitives.closed_form import MIN_PIECE, Leg, NoSolution
from needle_planner.search.lookahead import choose_exit, cone_legs, end_path, window_cost
from needle_planner.search.optimal import optimise, optimise_3d
from needle_planner.search.spatial import bending_twist, leg_options_3d, segments_3d
from needle_planner.verify import POSITION_TOLERANCE, passage_depths, plan_clearance, verify_plan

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
    if request.mode not in ("lookahead", "optimal"):
        raise InputError(f"mode: expected lookahead or optimal, got {request.mode!r}")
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


def _check_clear_of_obstacles(request: PlanRequest, obstacles, distance) -> None:
    """InputError naming the entry or the first waypoint closer than the margin to one of
    `obstacles` (2D polygons or 3D polyhedra), `distance(obstacle, point)` measuring it."""
    named = [("entry.position", request.entry_position)] + [
        (f"waypoints[{i}]", p) for i, p in enumerate(request.waypoints)
    ]
    for name, point in named:
        for j, obstacle in enumerate(obstacles):
            gap = distance(obstacle, point)
            if not keeps_margin(gap, request.margin):
                where = "inside" if gap == 0.0 else f"{gap * 1e3:.3f} mm from"
                raise InputError(
                    f"{name} lies {where} obstacles[{j}], closer than the margin "
                    f"{request.margin * 1e3:.3f} mm"
                )


def plan_request(
    request: PlanRequest, model: ForceModel, weights: CostWeights | None = None
) -> Plan:
    """Plan a request; the plan is verified before it is returned, whatever its status."""
    return _plan(request, model, weights or CostWeights(), time.perf_counter())


def plan_continuation(
    executing: tuple[Segment, ...],
    executed_waypoints,
    depth: float,
    request: PlanRequest,
    model: ForceModel,
    weights: CostWeights | None = None,
) -> Plan:
    """Replan during an insertion: a plan for `request` that repeats the executing plan's
    segments up to `depth` (m of insertion: where the needle will be when the new plan takes
    over) and from the pose there passes the request's waypoints that the executing plan had
    not passed by then. The waypoints it had passed (of `executed_waypoints`) must stand
    unchanged at the head of the request's, and the entry must be the same; the plan's
    splice_depth is `depth`. Verified as a whole, like any plan."""
    started = time.perf_counter()
    try:
        validate_request(request)
        passed = _passed_waypoints(executing, executed_waypoints, depth, request)
    except InputError as error:
        return failed(STATUS_INVALID_INPUT, str(error), time.perf_counter() - started)
    plan = _plan(request, model, weights or CostWeights(), started,
                 _truncated(executing, depth), passed)
    return replace(plan, splice_depth=depth) if plan.ok else plan


def _passed_waypoints(executing, executed_waypoints, depth: float, request) -> int:
    """How many waypoints the executing plan passes by `depth`, checked against the request;
    InputError naming what does not fit."""
    if not executing:
        raise InputError("executing plan: it has no segments to continue")
    total = sum(s.length for s in executing)
    if not (math.isfinite(depth) and 0.0 <= depth <= total + POSITION_TOLERANCE):
        raise InputError(
            f"depth: {depth} m is not within the executing plan (0 to {total:.6f} m)")
    first = executing[0]
    if math.dist(first.position, request.entry_position) > POSITION_TOLERANCE:
        raise InputError("entry.position: differs from the entry of the plan being executed")
    direction = tuple(c / math.hypot(*request.entry_direction) for c in request.entry_direction)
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


def _truncated(segments, depth: float) -> tuple[Segment, ...]:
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


def _plan(request, model, weights, started, prefix=(), passed=0) -> Plan:
    """The plan of a request from its entry, or after `prefix` (segments from the entry) through
    the waypoints from index `passed` on; verified, with its metrics."""

    def elapsed() -> float:
        return time.perf_counter() - started

    try:
        validate_request(request)
    except InputError as error:
        return failed(STATUS_INVALID_INPUT, str(error), elapsed())
    bounds = curvature_bounds(request, model)
    start, previous = _start_of(request, prefix)
    if request.dimensions == 3:
        try:
            polyhedra = polyhedron_field(request)
        except InputError as error:
            return failed(STATUS_INVALID_INPUT, str(error), elapsed())
        segments = _plan_3d(start, previous, request.waypoints[passed:], request.mode,
                            request.margin, polyhedra, bounds, model, weights)
        notes = []
    else:
        obstacles, notes = obstacle_field(request)
        try:
            _check_clear_of_obstacles(request, obstacles.obstacles,
                                      lambda o, p: point_distance(o, (p[0], p[1])))
        except InputError as error:
            return failed(STATUS_INVALID_INPUT, str(error), elapsed())
        segments = _plan_2d(start, previous, request.waypoints[passed:], request.mode,
                            obstacles, bounds, model, weights)
    if isinstance(segments, NoSolution):
        reason = segments.reason
        if passed:  # name waypoints as the request does, not from the first one left
            reason = re.sub(r"waypoints\[(\d+)\]", lambda m: f"waypoints[{int(m[1]) + passed}]",
                            reason)
        return failed(STATUS_INFEASIBLE, reason, elapsed())
    segments = [*prefix, *segments]
    problems = verify_plan(segments, request, bounds)
    if problems:
        # A planner defect, never expected: refuse rather than publish an unverified plan.
        return failed(
            STATUS_INFEASIBLE, "plan failed verification: " + "; ".join(problems), elapsed()
        )
    pieces = [(s.curvature, s.length) for s in segments]
    metrics = Metrics(
        length=sum(length for _, length in pieces),
        curvature_changes=curvature_changes([k for k, _ in pieces]),
        twists=sum(1 for s in segments if s.twist != 0.0),
        work=work(pieces, model, weights.insertion_force),
        max_curvature=max(abs(k) for k, _ in pieces),
        min_clearance=plan_clearance(segments, request),
        planning_time_s=elapsed(),
    )
    return Plan(STATUS_OK, "; ".join(notes), tuple(segments), metrics)


def _start_of(request, prefix):
    """(pose, curvature of the last piece or None) to plan from: the entry, or the end of the
    prefix; a Pose2D in 2D, a Frame in 3D."""
    if not prefix:
        if request.dimensions == 3:
            return Frame.of(request.entry_position, entry_frame(request.entry_direction)), None
        (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
        return Pose2D(x, y, math.atan2(dy, dx)), None
    position, rotation = segment_end(prefix[-1])
    if request.dimensions == 3:
        return Frame.of(position, rotation), prefix[-1].curvature
    return Pose2D(position[0], position[1], math.atan2(rotation[1][0], rotation[0][0])), \
        prefix[-1].curvature


def _plan_2d(start, previous, waypoints, mode, obstacles, bounds, model, weights):
    points = [(p[0], p[1]) for p in waypoints]
    groups = _plan_legs(start, previous, points, obstacles, bounds, model, weights)
    if mode == "optimal":
        # The global search also runs where the look-ahead found nothing: it may find a plan.
        found = optimise(start, points, None if isinstance(groups, NoSolution) else groups,
                         lambda leg: _clear(leg, obstacles), bounds, model, weights)
        groups = groups if found is None else found
    if isinstance(groups, NoSolution):
        return groups
    legs = [leg for group in groups for leg in group]
    pose = start
    segments: list[Segment] = []
    for curvature, length in (piece for leg in legs for piece in leg.pieces):
        if segments and segments[-1].curvature == curvature:
            # One segment where a leg continues with the previous leg's curvature.
            last = segments.pop()
            segments.append(replace(last, length=last.length + length))
        else:
            segments.append(
                Segment((pose.x, pose.y, 0.0), yaw_quaternion(pose.heading), curvature, length)
            )
        pose = pose.advance(curvature, length)
    return segments


def polyhedron_field(request: PlanRequest) -> list[Polyhedron]:
    """The 3D request's obstacles as convex polyhedra; InputError naming a degenerate one, or
    the entry or a waypoint closer than the margin to one."""
    polyhedra = []
    for j, vertices in enumerate(request.obstacles):
        try:
            polyhedra.append(polyhedron_hull(vertices))
        except ValueError as error:
            raise InputError(f"obstacles[{j}].vertices: {error}") from None
    _check_clear_of_obstacles(request, polyhedra, point_distance_3d)
    return polyhedra


def _plan_3d(entry, previous_curvature, waypoints, mode, margin, polyhedra, bounds, model,
             weights):
    points = list(waypoints)

    def leg_options(pose, goal, following, field, previous, reasons):
        return _options(pose, goal, following, field, bounds, model, weights, previous, reasons)

    def window_cost_3d(following, after):
        """Cost of a leg over the window: its pieces and twist, the closed-form estimate of the
        next leg (to `following`) in that leg's own plane, and the twists both need."""

        def cost(twist, pieces, end, previous):
            total = pieces_cost(pieces, model, weights, previous if twist == 0.0 else None)
            total += weights.twist * (twist != 0.0)
            if following is None:
                return total
            turn = bending_twist(end, following, after)
            plane = end.twisted(turn) if turn else end
            fx, fy, _ = plane.to_local(following)
            last = pieces[-1][0] if turn == 0.0 else None
            total += window_cost(Leg(Pose2D(0.0, 0.0, 0.0), ()), (fx, fy), bounds, model,
                                 weights, last)
            total += weights.twist * (turn != 0.0)
            if after is not None and bending_twist(plane, after) != 0.0:
                total += weights.twist  # the leg after it must twist as well
            return total

        return cost

    def options(i: int, state, reasons: list[str]):
        frame, previous = state or (entry, previous_curvature)
        following = points[i + 1] if i + 1 < len(points) else None
        after = points[i + 2] if i + 2 < len(points) else None
        return leg_options_3d(frame, previous, points[i], following, after, polyhedra,
                              margin, lambda *args: leg_options(*args, reasons),
                              window_cost_3d(following, after))

    legs = plan_legs(len(points), options)
    if isinstance(legs, NoSolution):
        return legs
    if mode == "optimal":
        legs = optimise_3d(entry, previous_curvature, points, legs,
                           lambda i, state: options(i, state, []), polyhedra, margin, bounds,
                           model, weights)
    return segments_3d(entry, legs)


# Alternatives tried per leg where the look-ahead's leg meets an obstacle: legs over the whole
# cone of exit headings (SCAN_SAMPLES + 1 curvatures per family), then corner routes (cheapest
# first) at growing offsets (m, added to the margin) that leave the curved path more room to
# round a corner.
REACH = 0.25
SCAN_SAMPLES = 16
PRE_TURNS = tuple(math.radians(a) for a in (5.0, 10.0, 20.0, 40.0))
ROUTES_PER_OFFSET = 4
EXTRA_OFFSETS = (0.0, 0.001, 0.003)
# When a waypoint cannot be reached from the exit chosen at the one before, up to this many of
# the earlier leg's collision-free alternatives are tried (depth one: polynomial, not a search
# over every combination); alternatives differ in exit heading by at least DISTINCT_EXIT rad.
BACKTRACK = 4
DISTINCT_EXIT = math.radians(5.0)


def plan_legs(count: int, options):
    """The chosen option of each of `count` waypoints in order, or NoSolution naming the
    waypoint not reached.

    `options(i, state, reasons)` yields the options (result, end state) of the leg to waypoint
    i from `state` (None: the entry), best first, and appends why to `reasons` when it has none.
    Each leg takes its first option; when the next waypoint has none from its end, the leg's
    next options are tried, up to BACKTRACK of them."""
    chosen = []
    reasons: list[str] = []
    current = options(0, None, reasons)
    option = next(current, None)
    if option is None:
        return NoSolution(f"waypoints[0]: {reasons[-1]}")
    for i in range(count - 1):
        for _ in range(BACKTRACK):
            next_reasons: list[str] = []
            upcoming = options(i + 1, option[1], next_reasons)
            following = next(upcoming, None)
            if following is not None:
                break
            option = next(current, None)
            if option is None:
                break
        if following is None:
            return NoSolution(
                f"waypoints[{i + 1}]: {next_reasons[-1]}, from every exit tried at "
                f"waypoints[{i}]"
            )
        chosen.append(option[0])
        current, option = upcoming, following
    chosen.append(option[0])
    return chosen


def _plan_legs(start, previous_curvature, points, obstacles, bounds, model, weights):
    """2D legs through every point in order (a list of legs per point), or NoSolution naming
    the waypoint not reached."""

    def options(i: int, state, reasons: list[str]):
        pose, previous = state or (start, previous_curvature)
        following = points[i + 1] if i + 1 < len(points) else None
        for legs in _options(pose, points[i], following, obstacles, bounds, model, weights,
                             previous, reasons):
            yield legs, (legs[-1].end, legs[-1].pieces[-1][0])

    return plan_legs(len(points), options)


def _options(pose, goal, following, obstacles, bounds, model, weights, previous, reasons):
    """Collision-free legs to `goal` (each a list of legs), best first: the look-ahead's leg,
    then the cone's other legs by window cost, then legs through the visibility graph's corner
    routes, next-best after next-best. Appends the reason to `reasons` when none is left."""
    direct = _choose(pose, goal, following, bounds, model, weights, previous)
    if isinstance(direct, NoSolution):
        reasons.append(direct.reason)
        return
    if not obstacles.obstacles:
        yield [direct]
        return
    exits: list[float] = []

    def distinct(legs) -> bool:
        heading = legs[-1].end.heading
        if any(abs(math.remainder(heading - e, TAU)) < DISTINCT_EXIT for e in exits):
            return False
        exits.append(heading)
        return True

    if _clear(direct, obstacles) and distinct([direct]):
        yield [direct]
    scanned = _clear_cone_legs(pose, goal, following, obstacles, bounds, model, weights,
                               previous)

    def cost(legs) -> float:
        pieces = tuple(piece for leg in legs for piece in leg.pieces)
        return window_cost(Leg(pose, pieces), following, bounds, model, weights, previous)

    if scanned and not _loops(scanned[0]):
        yield from ([leg] for leg in scanned if distinct([leg]))
        scanned = []
    # Corners of the obstacles near the leg: within a quarter of its length, or of a turning
    # circle's diameter, of the box around its ends (farther corners seldom help, and cost).
    reach = REACH * max(math.dist((pose.x, pose.y), goal), 2.0 / bounds.arc_max)
    routed, tried = [], 0
    for extra in EXTRA_OFFSETS:
        graph = VisibilityGraph(obstacles, (pose.x, pose.y), goal, extra, reach)
        for route in graph.routes(weights, ROUTES_PER_OFFSET):
            tried += 1
            legs = _leg_through(pose, route[1:], following, obstacles, bounds, model, weights,
                                previous)
            if isinstance(legs, NoSolution):
                continue
            if scanned:
                routed.append(legs)  # ranked with the looping cone legs below
            elif distinct(legs):
                yield legs
    # The cone's best leg loops: corner routes may get there without, so all are ranked.
    for legs in sorted([[leg] for leg in scanned] + routed, key=cost):
        if distinct(legs):
            yield legs
    reasons.append(
        f"no collision-free leg found to it (no clear one among {SCAN_SAMPLES + 1} exit "
        f"curvatures per family, {tried} corner routes tried)"
    )


def _loops(leg) -> bool:
    """The leg turns by more than half a turn in all."""
    return sum(abs(k) * length for k, length in leg.pieces) > math.pi


def _choose(pose, point, after, bounds, model, weights, previous):
    """The look-ahead's leg to `point` (the end path when there is no point after)."""
    choice = (end_path(pose, point, bounds, model, weights, previous) if after is None
              else choose_exit(pose, point, after, bounds, model, weights, previous))
    return choice if isinstance(choice, NoSolution) else choice.leg


def _clear_cone_legs(pose, point, after, obstacles, bounds, model, weights, previous):
    """The cone's legs to `point` that keep the margin, cheapest window cost first. When none
    does, the same after a first tightest arc turning either way by each of PRE_TURNS: an
    S-bend that steps sideways past an obstacle the single-turn legs cannot clear."""
    legs = [leg for leg in cone_legs(pose, point, bounds, SCAN_SAMPLES) if _clear(leg, obstacles)]
    if not legs and bounds.arc_min <= bounds.arc_max:
        k = bounds.arc_max
        for side in (1, -1):
            for turn in PRE_TURNS:
                first = (side * k, turn / k)
                if not _clear(Leg(pose, (first,)), obstacles):
                    break  # a longer first arc meets the same obstacle
                bend = pose.advance(*first)
                legs += [
                    Leg(pose, (first, *leg.pieces))
                    for leg in cone_legs(bend, point, bounds, SCAN_SAMPLES)
                    if _clear(leg, obstacles)
                ]
    return sorted(legs, key=lambda leg: window_cost(leg, after, bounds, model, weights, previous))


def _leg_through(pose, route, following, obstacles, bounds, model, weights, previous):
    """Collision-free legs through the route's points (corners, then the waypoint), each the
    look-ahead's leg where it is clear and does not loop, else the cheapest clear leg of its
    cone, one without a loop where there is one."""
    legs = []
    for j, point in enumerate(route):
        after = route[j + 1] if j + 1 < len(route) else following
        if j + 1 < len(route) and min(math.dist((pose.x, pose.y), point),
                                      math.dist(point, route[j + 1])) < COINCIDENT:
            continue  # a corner where the tip already is, or at the next point: no steering
        leg = _choose(pose, point, after, bounds, model, weights, previous)
        if isinstance(leg, NoSolution):
            return leg
        clear = _clear(leg, obstacles)
        if not clear or _loops(leg):
            # Rounding a corner with a loop defeats the route: a clear leg without one first.
            scanned = _clear_cone_legs(pose, point, after, obstacles, bounds, model, weights,
                                       previous)
            plain = [other for other in scanned if not _loops(other)]
            if plain:
                leg = plain[0]
            elif not clear:
                if not scanned:
                    return NoSolution("no clear leg to a corner")
                leg = scanned[0]
        legs.append(leg)
        pose = leg.end
        previous = leg.pieces[-1][0] if leg.pieces else previous
    return legs


def _clear(leg, obstacles) -> bool:
    return obstacles.keeps_margin_along(leg.start, list(leg.pieces))
