"""A 2D plan: look-ahead legs through every waypoint in order (search.candidates), improved by
optimal mode's program when asked (search.optimal), joined into segments."""

from __future__ import annotations

from dataclasses import replace

from needle_planner.geometry.frames import Pose2D, yaw_quaternion
from needle_planner.model.plan import Segment
from needle_planner.primitives.legs import NoSolution
from needle_planner.search.candidates import leg_candidates, loops, plan_legs
from needle_planner.search.context import PlanningContext
from needle_planner.search.optimal import optimise


def plan_2d(context: PlanningContext, start: Pose2D, previous: float | None, waypoints,
            mode: str) -> list[Segment] | NoSolution:
    """The segments from `start` (after a piece of curvature `previous`, None at the entry)
    through the waypoints ((x, y, z = 0) in order), or NoSolution naming the one not reached."""
    points = [(p[0], p[1]) for p in waypoints]
    first, second = look_ahead_passes(context, start, previous, points)
    groups = _cheaper(context, previous, first, second)
    if mode in ("optimal", "anytime"):  # anytime: within the context's budget from here
        # The global search also runs where the look-ahead found nothing: it may find a plan.
        # It starts from the first pass's plan (its exits are among the program's headings),
        # and the second pass's is kept where it is cheaper still.
        context = context.improving()
        checker = context.checker
        found = optimise(context, start, points,
                         None if isinstance(first, NoSolution) else first,
                         lambda leg: checker.keeps_margin_along(leg.start, list(leg.pieces)))
        groups = _cheaper(context, previous, first if found is None else found, second)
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


def look_ahead_legs(context: PlanningContext, start: Pose2D, previous_curvature, points):
    """2D legs through every point in order (a list of legs per point), or NoSolution naming
    the waypoint not reached: the cheaper plan of `look_ahead_passes`."""
    return _cheaper(context, previous_curvature,
                    *look_ahead_passes(context, start, previous_curvature, points))


def look_ahead_passes(context: PlanningContext, start: Pose2D, previous_curvature, points):
    """(first, second): the look-ahead's plans (legs per point, or NoSolution naming the
    waypoint not reached). The first takes each leg's best candidate (search.candidates).
    Where it finds none, or one longer than the context's max_length (its loops can be metres
    long, at the widest calibrated arc), the second runs with the candidates that loop last
    and backtracking past them; otherwise the second is None."""

    def search(loops_last: bool):
        def options(i: int, state, reasons: list[str]):
            pose, previous = state or (start, previous_curvature)
            following = points[i + 1] if i + 1 < len(points) else None
            for legs in leg_candidates(context, pose, points[i], following, previous, reasons,
                                       loops_last):
                yield legs, (legs[-1].end, legs[-1].pieces[-1][0])

        looping = (lambda option: any(loops(leg) for leg in option[0])) if loops_last else (
            lambda option: False)
        return plan_legs(len(points), options, context.out_of_time, looping)

    first = search(False)
    if not isinstance(first, NoSolution) and sum(
            length for group in first for leg in group for _, length in leg.pieces
    ) <= context.max_length:
        return first, None
    return first, search(True)


def _cheaper(context: PlanningContext, previous_curvature, first, second):
    """The cheaper of two plans (legs per point), `first` where `second` is None or none."""
    if second is None or isinstance(second, NoSolution):
        return first
    if isinstance(first, NoSolution):
        return second
    return min(first, second, key=lambda groups: context.objective.pieces_cost(
        [piece for group in groups for leg in group for piece in leg.pieces], previous_curvature))
