"""Bending planes in 3D (seed II.H): the twist that turns the ribbon's plane onto a waypoint,
and the aim that keeps a run of coplanar waypoints in one plane.

The plane of a leg is spanned by the tangent and the waypoint, so reaching it takes one twist
(a rotation of the ribbon about the tangent, ARCHITECTURE.md frames) at the leg's first segment,
by at most a quarter turn either way: the ribbon bends to both sides, so the curvature's sign
covers the other half. A waypoint already in the current plane needs no twist; one straight
ahead leaves the plane free, and the plane toward the waypoint after it is taken.
"""

from __future__ import annotations

import math

from needle_planner.geometry.frames import Frame, cross, dot, sub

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
