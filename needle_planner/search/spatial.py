"""3D legs, plane by plane (seed II.H): each leg lies in one bending plane, planned there in 2D.

The plane of a leg is spanned by the tangent and the waypoint, so reaching it takes one twist
(a rotation of the ribbon about the tangent, ARCHITECTURE.md frames) at the leg's first segment,
by at most a quarter turn either way: the ribbon bends to both sides, so the curvature's sign
covers the other half. A waypoint already in the current plane needs no twist; one straight
ahead leaves the plane free, and the plane toward the waypoint after it is taken. Inside the
plane the 2D search runs unchanged (look-ahead toward the next waypoint's projection onto the
plane, the cone and S-bend alternatives, corner routes around obstacles, backtracking), with each
polyhedron replaced by its conservative section (`polyhedra.plane_section`). The verifier then
checks the assembled plan in 3D, clearance from the polyhedra included.
"""

from __future__ import annotations

import math

from needle_planner.collision.checker import ObstacleField
from needle_planner.collision.polygon import Obstacle
from needle_planner.collision.polyhedron import Polyhedron, plane_section
from needle_planner.geometry.frames import Frame, Pose2D, cross, dot, matrix_to_quaternion, sub
from needle_planner.model.plan import Segment

# A waypoint whose bending plane is within this angle (rad) of the current one needs no twist:
# over a 10 cm leg it is 0.1 nm out of plane, far below the plan's position tolerance.
PLANE_TOLERANCE = 1e-9


def bending_twist(frame: Frame, goal, following=None) -> float:
    """The twist (rad, in (-pi/2, pi/2]) that turns the frame's bending plane onto `goal`.

    A goal straight ahead (or behind) lies in every plane: the plane toward `following` is
    taken when there is one, else the current plane is kept."""
    for target in (goal, following):
        if target is None:
            return 0.0
        _, by, bz = frame.to_local(target)
        lateral = math.hypot(by, bz)
        if lateral > PLANE_TOLERANCE * math.dist(target, frame.position):
            twist = math.atan2(bz, by)
            if twist > math.pi / 2.0:
                twist -= math.pi
            elif twist <= -math.pi / 2.0:
                twist += math.pi
            return 0.0 if abs(twist) <= PLANE_TOLERANCE else twist
    return 0.0


def plane_obstacles(polyhedra: list[Polyhedron], plane: Frame, margin: float) -> ObstacleField:
    """The polyhedra near the plane as 2D obstacles in its coordinates (conservative sections)."""
    sections = []
    for polyhedron in polyhedra:
        if abs(plane.to_local(polyhedron.centre)[2]) > polyhedron.radius + margin:
            continue  # the whole polyhedron is further from the plane than the margin
        section = plane_section(polyhedron, plane, margin)
        if section:
            sections.append(Obstacle(tuple(section)))
    return ObstacleField(sections, margin)


def plane_keeping_aim(plane: Frame, goal, following, after):
    """Where in `plane`'s x-y coordinates to aim the exit at `goal` so that the next leg's
    bending plane also holds `after`: along the line where this plane meets the plane through
    goal, following and after. None when there is no such line (the three points collinear,
    or their plane is this one) or it points away from `following`.

    The next leg then reaches `following` in the plane of the three, and the leg after it
    needs no twist: a run of coplanar waypoints is flown in its own plane after one twist,
    where aiming at each projection twists at every one."""
    if following is None or after is None:
        return None
    ahead = sub(following, goal)
    normal = cross(ahead, sub(after, goal))
    scale = dot(ahead, ahead)
    if dot(normal, normal) <= (PLANE_TOLERANCE * scale) ** 2:
        return None
    line = cross(plane.axis(2), normal)
    norm = math.sqrt(dot(line, line))
    if norm <= PLANE_TOLERANCE * math.sqrt(dot(normal, normal)):
        return None  # the three points' plane is this plane already
    if dot(line, ahead) < 0.0:
        line = tuple(-c for c in line)
    if dot(line, ahead) <= PLANE_TOLERANCE * norm * math.sqrt(scale):
        return None
    reach = math.sqrt(scale) / norm
    gx, gy, _ = plane.to_local(goal)
    return (gx + reach * dot(line, plane.axis(0)), gy + reach * dot(line, plane.axis(1)))


def leg_options_3d(frame: Frame, previous, goal, following, after, polyhedra, margin,
                   leg_options, window_cost):
    """Options (twist, pieces) of the leg from `frame` to `goal`, each with its end state
    (frame, last curvature), best first.

    `leg_options(pose, goal, aim, field, previous)` is the 2D search in the leg's plane, its exit
    aimed at `aim`. Two aims compete: the seed's, the projection of `following` onto the plane,
    and `plane_keeping_aim`. `window_cost(twist, pieces, end frame, previous)` judges their
    first options over the window (this leg, the next, the twists of both), and the cheaper
    aim's options come first."""
    twist = bending_twist(frame, goal, following)
    plane = frame.twisted(twist) if twist else frame
    gx, gy, _ = plane.to_local(goal)
    field = plane_obstacles(polyhedra, plane, margin)
    aims = [None if following is None else plane.to_local(following)[:2]]
    keeping = plane_keeping_aim(plane, goal, following, after)
    if keeping is not None:
        aims.append(keeping)

    def options(aim):
        for legs in leg_options(Pose2D(0.0, 0.0, 0.0), (gx, gy), aim, field,
                                previous if twist == 0.0 else None):
            pieces = [piece for leg in legs for piece in leg.pieces]
            end = plane
            for curvature, length in pieces:
                end = end.advance(curvature, length)
            yield (twist, pieces), (end, pieces[-1][0])

    streams = []
    for aim in aims:
        stream = options(aim)
        first = next(stream, None)
        if first is not None:
            (_, pieces), (end, _) = first
            streams.append((window_cost(twist, pieces, end, previous), first, stream))
    for _, first, stream in sorted(streams, key=lambda item: item[0]):
        yield first
        yield from stream


def segments_3d(entry: Frame, legs) -> list[Segment]:
    """Segments of (twist, pieces) legs from the entry frame; a leg's twist goes on its first
    segment, and a piece continuing the previous curvature without a twist joins its segment."""
    segments: list[Segment] = []
    frame = entry
    for twist, pieces in legs:
        for j, (curvature, length) in enumerate(pieces):
            turn = twist if j == 0 else 0.0
            if turn:
                frame = frame.twisted(turn)
            if not turn and segments and segments[-1].curvature == curvature:
                last = segments.pop()
                segments.append(Segment(last.position, last.orientation, curvature,
                                        last.length + length, last.twist))
            else:
                segments.append(Segment(frame.position, matrix_to_quaternion(frame.rotation),
                                        curvature, length, turn))
            frame = frame.advance(curvature, length)
    return segments
