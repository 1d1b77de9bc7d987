"""A 2D plan: look-ahead legs through every waypoint in order (search.candidates), improved by
optimal mode's program when asked (search.optimal), joined into segments."""

from __future__ import annotations

from dataclasses import replace

from needle_planner.geometry.frames import Pose2D, yaw_quaternion
from needle_planner.model.plan import Segment
from needle_planner.primitives.legs import NoSolution
from needle_planner.search.candidates import leg_candidates, plan_legs
from needle_planner.search.context import PlanningContext
from needle_planner.search.optimal import optimise


def plan_2d(context: PlanningContext, start: Pose2D, previous: float | None, waypoints,
            mode: str) -> list[Segment] | NoSolution:
    """The segments from `start` (after a piece of curvature `previous`, None at the entry)
    through the waypoints ((x, y, z = 0) in order), or NoSolution naming the one not reached."""
    points = [(p[0], p[1]) for p in waypoints]
    groups = look_ahead_legs(context, start, previous, points)
    if mode in ("optimal", "anytime"):  # anytime: within the context's budget from here
        # The global search also runs where the look-ahead found nothing: it may find a plan.
        context = context.improving()
        checker = context.checker
        found = optimise(context, start, points,
                         None if isinstance(groups, NoSolution) else groups,
                         lambda leg: checker.keeps_margin_along(leg.start, list(leg.pieces)))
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


def look_ahead_legs(context: PlanningContext, start: Pose2D, previous_curvature, points):
    """2D legs through every point in order (a list of legs per point), or NoSolution naming
    the waypoint not reached."""

    def options(i: int, state, reasons: list[str]):
        pose, previous = state or (start, previous_curvature)
        following = points[i + 1] if i + 1 < len(points) else None
        for legs in leg_candidates(context, pose, points[i], following, previous, reasons):
            yield legs, (legs[-1].end, legs[-1].pieces[-1][0])

    return plan_legs(len(points), options, context.out_of_time)
