"""Conversions between needle_msgs messages and the core dataclasses (ROS adapter layer)."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

from geometry_msgs.msg import Point, Pose
from needle_msgs.msg import Obstacle, PlanMetrics, WaypointList
from needle_msgs.msg import Plan as PlanMsg
from needle_msgs.msg import Segment as SegmentMsg

from needle_planner import __version__
from needle_planner.geometry.frames import (
    quaternion_to_matrix,
    rotate,
    unit_vector,
    yaw_quaternion,
)
from needle_planner.model.plan import (
    STATUS_INFEASIBLE,
    STATUS_INVALID_INPUT,
    STATUS_OK,
    InputError,
    Metrics,
    Plan,
    PlanRequest,
    Segment,
)

STATUS_TO_MSG = {
    STATUS_OK: PlanMsg.STATUS_OK,
    STATUS_INVALID_INPUT: PlanMsg.STATUS_INVALID_INPUT,
    STATUS_INFEASIBLE: PlanMsg.STATUS_INFEASIBLE,
}
STATUS_FROM_MSG = {value: key for key, value in STATUS_TO_MSG.items()}


def _xyz(point) -> tuple[float, float, float]:
    return (point.x, point.y, point.z)


def _quaternion(orientation) -> tuple[float, float, float, float]:
    return (orientation.x, orientation.y, orientation.z, orientation.w)


def point_msg(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def pose_msg(position, orientation) -> Pose:
    pose = Pose()
    pose.position = point_msg(position)
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (
        float(c) for c in orientation
    )
    return pose


def entry_direction(orientation: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """The tip frame's x axis (insertion direction) of an entry orientation."""
    norm = math.sqrt(sum(c * c for c in orientation))
    if not math.isfinite(norm):
        raise InputError(f"entry.orientation: not finite: {list(orientation)}")
    if norm < 1e-6 or abs(norm - 1.0) > 1e-3:
        raise InputError(f"entry.orientation: not a unit quaternion (norm {norm:.6g})")
    unit = tuple(c / norm for c in orientation)
    return rotate(quaternion_to_matrix(unit), (1.0, 0.0, 0.0))


def request_from_msg(msg: WaypointList, obstacles: list[Obstacle]) -> PlanRequest:
    """A PlanRequest from a WaypointList and the latest obstacles; raises InputError.

    The request is planar (2D) when the entry pose and every waypoint lie in z = 0 and the
    entry orientation only turns about z.
    """
    return _request(msg.entry, msg.points, msg.min_radius, msg.margin, obstacles)


def request_from_plan_msg(msg: PlanMsg) -> PlanRequest:
    """The request a Plan message says it was made for (for the driver's own verification).
    A plan from a measured tip pose (start_depth > 0) starts in the entry's whole orientation,
    its roll included (in 3D: the ribbon's bending plane there)."""
    request = _request(msg.entry, msg.waypoints, msg.min_radius, msg.margin,
                       list(msg.obstacles))
    if msg.start_depth > 0.0 and request.dimensions == 3:
        orientation = _quaternion(msg.entry.orientation)
        norm = math.sqrt(sum(c * c for c in orientation))  # a unit one: entry_direction
        request = replace(request, entry_orientation=tuple(c / norm for c in orientation))
    return request


def request_echo(request: PlanRequest) -> tuple[WaypointList, list[Obstacle]]:
    """The WaypointList and obstacles a Plan message echoes for a request that is not the
    console's (the closed loop's, from a measured pose: its entry in its whole orientation)."""
    msg = waypoint_list_msg(request)
    if request.entry_orientation is not None:
        msg.entry = pose_msg(request.entry_position, request.entry_orientation)
    return msg, obstacle_msgs(request)


def _request(entry: Pose, points, min_radius: float, margin: float, obstacles) -> PlanRequest:
    position = _xyz(entry.position)
    orientation = _quaternion(entry.orientation)
    direction = entry_direction(orientation)
    waypoints = tuple(_xyz(p) for p in points)
    hulls = obstacle_vertices(obstacles)
    planar = (
        all(p[2] == 0.0 for p in (position, *waypoints))
        and abs(orientation[0]) < 1e-12
        and abs(orientation[1]) < 1e-12
    )
    if planar:
        direction = (direction[0], direction[1], 0.0)
    return PlanRequest(
        entry_position=position,
        entry_direction=direction,
        waypoints=waypoints,
        min_radius=min_radius,
        margin=margin,
        obstacles=hulls,
        dimensions=2 if planar else 3,
    )


def obstacle_vertices(obstacles) -> tuple[tuple[tuple[float, float, float], ...], ...]:
    """The vertex sets of needle_msgs/Obstacle messages, as a PlanRequest holds them."""
    return tuple(tuple(_xyz(v) for v in obstacle.vertices) for obstacle in obstacles)


def waypoint_list_msg(request: PlanRequest) -> WaypointList:
    """The WaypointList a console publishes for a request (2D: yaw-only entry orientation)."""
    msg = WaypointList()
    dx, dy, dz = request.entry_direction
    if request.dimensions == 2:
        orientation = yaw_quaternion(math.atan2(dy, dx))
    else:
        orientation = _quaternion_from_x_axis((dx, dy, dz))
    msg.entry = pose_msg(request.entry_position, orientation)
    msg.points = [point_msg(p) for p in request.waypoints]
    msg.min_radius = float(request.min_radius)
    msg.margin = float(request.margin)
    return msg


def obstacle_msgs(request: PlanRequest) -> list[Obstacle]:
    return [Obstacle(vertices=[point_msg(v) for v in hull]) for hull in request.obstacles]


def _quaternion_from_x_axis(direction) -> tuple[float, float, float, float]:
    """The shortest rotation taking +x to `direction` (a non-zero vector)."""
    if not any(direction) or not all(map(math.isfinite, direction)):
        return (0.0, 0.0, 0.0, 0.0)  # rejected by the planner as "not a unit quaternion"
    x, y, z = unit_vector(direction)
    if x < -1.0 + 1e-12:
        return (0.0, 0.0, 1.0, 0.0)
    w = math.sqrt((1.0 + x) / 2.0)
    return (0.0, -z / (2.0 * w), y / (2.0 * w), w)


def plan_msg(
    plan: Plan, plan_id: int, request: WaypointList | None, obstacles: list[Obstacle],
    continues: int = 0,
) -> PlanMsg:
    """The Plan message, echoing what it was planned for so a consumer can verify it;
    `continues` is the id of the plan a continuation (plan.splice_depth) takes over from."""
    msg = PlanMsg()
    msg.plan_id = plan_id
    msg.continues_plan_id = continues
    msg.splice_depth = float(plan.splice_depth)
    msg.start_depth = float(plan.start_depth)
    msg.status = STATUS_TO_MSG[plan.status]
    msg.reason = plan.reason
    msg.calibration_id = plan.calibration_id
    msg.calibration_source = plan.calibration_source
    msg.software_version = __version__
    msg.segments = [
        SegmentMsg(
            start=pose_msg(s.position, s.orientation),
            curvature=float(s.curvature),
            length=float(s.length),
            twist=float(s.twist),
        )
        for s in plan.segments
    ]
    m = plan.metrics
    msg.metrics = PlanMetrics(
        length=float(m.length),
        curvature_changes=m.curvature_changes,
        twists=m.twists,
        work=float(m.work),
        max_curvature=float(m.max_curvature),
        min_clearance=math.nan if m.min_clearance is None else float(m.min_clearance),
        polyline_ratio=float(m.polyline_ratio),
        planning_time=float(m.planning_time_s),
    )
    if request is not None:
        msg.header = request.header
        msg.entry = request.entry
        msg.waypoints = list(request.points)
        msg.obstacles = list(obstacles)
        msg.min_radius = request.min_radius
        msg.margin = request.margin
    return msg


def plan_from_msg(msg: PlanMsg) -> Plan:
    m = msg.metrics
    return Plan(
        status=STATUS_FROM_MSG.get(msg.status, STATUS_INVALID_INPUT),
        reason=msg.reason,
        segments=tuple(
            Segment(
                _xyz(s.start.position), _quaternion(s.start.orientation), s.curvature, s.length,
                s.twist,
            )
            for s in msg.segments
        ),
        metrics=Metrics(
            length=m.length,
            curvature_changes=m.curvature_changes,
            twists=m.twists,
            work=m.work,
            max_curvature=m.max_curvature,
            min_clearance=None if math.isnan(m.min_clearance) else m.min_clearance,
            polyline_ratio=m.polyline_ratio,
            planning_time_s=m.planning_time,
        ),
        splice_depth=msg.splice_depth,
        start_depth=msg.start_depth,
        calibration_id=msg.calibration_id,
        calibration_source=msg.calibration_source,
    )


def plan_msg_prefix(raw: bytes) -> tuple[int, int]:
    """(plan_id, number of segments) of a serialized needle_msgs/Plan (CDR, as DDS carries it),
    read from its first fields without building the message: so a message too big to take is
    refused before rclpy makes Python objects of it (seconds, the GIL held, for 10^5 segments).
    InputError when the bytes are not such a message's prefix."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        raise InputError("plan message: not CDR (bad encapsulation header)")
    order = "<" if raw[1] == 1 else ">"
    body = memoryview(raw)[4:]
    offset = 0

    def uint32() -> int:
        nonlocal offset
        offset += -offset % 4
        if offset + 4 > len(body):
            raise InputError("plan message: truncated")
        (value,) = struct.unpack_from(order + "I", body, offset)
        offset += 4
        return value

    def skip_string() -> None:
        nonlocal offset
        length = uint32()
        if offset + length > len(body):
            raise InputError("plan message: a string runs past its end")
        offset += length

    uint32()  # header.stamp.sec
    uint32()  # header.stamp.nanosec
    skip_string()  # header.frame_id
    plan_id = uint32()
    offset += 1  # status (uint8)
    skip_string()  # reason
    return plan_id, uint32()  # segments: the sequence's length
