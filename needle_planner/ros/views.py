"""What RViz and Foxglove show of a plan: nav_msgs/Path poses along it and a MarkerArray of the
waypoints, the obstacles and the segments coloured by curvature.

The path has poses at most `path_step` apart, but never more than MOST_POSES in all (and each
segment's two ends): beyond MOST_POSES x path_step of plan (2 m at the default 0.5 mm, twice
the longest plan allowed by default) they are spread evenly instead. The segment markers are
sampled the same way.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from needle_planner.geometry.segments import sample_plan
from needle_planner.live.drawing import MOST_POSES, curvature_rgba, obstacle_points
from needle_planner.model.plan import Plan

CDR_LE = b"\x00\x01\x00\x00"  # the encapsulation header of little-endian CDR


def curvature_colour(curvature: float, limit: float) -> ColorRGBA:
    """live.drawing.curvature_rgba's colour as a message."""
    r, g, b, a = curvature_rgba(curvature, limit)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def path_cdr(plan: Plan, header: Header, step: float) -> bytes:
    """The plan's nav_msgs/Path, serialized (CDR, little endian, as rclpy publishes raw): its
    poses at most `step` (m) apart, at most MOST_POSES of them (the module docstring), each
    stamped with `header`. Built in bulk from sample_plan's arrays: a few ms for MOST_POSES
    poses, where building PoseStamped messages one by one took 40 us each."""
    if plan.segments:
        samples = sample_plan(plan.segments, step, MOST_POSES)
        poses = np.concatenate([np.hstack([p, q]) for p, q in samples])
    else:
        poses = np.zeros((0, 7))
    return poses_cdr(poses, header)


def poses_cdr(poses: np.ndarray, header: Header) -> bytes:
    """A nav_msgs/Path of `poses` (rows: x, y, z, then the quaternion x, y, z, w), serialized
    (CDR, little endian), each pose stamped with `header`."""
    frame = header.frame_id.encode("utf-8") + b"\0"
    stamp = struct.pack("<iI", header.stamp.sec, header.stamp.nanosec)
    stamped = stamp + struct.pack("<I", len(frame)) + frame  # every pose's own header
    body = bytearray(stamped)
    body += bytes(-len(body) % 4) + struct.pack("<I", len(poses))

    def pose_offset(start: int) -> int:  # where a PoseStamped's 7 doubles begin after `start`
        return start + len(stamped) + (-(start + len(stamped)) % 8)

    for row in poses[:1]:  # the first pose: the sequence may leave it 4 bytes off 8
        start = len(body)
        body += stamped + bytes(pose_offset(start) - start - len(stamped))
        body += row.astype("<f8").tobytes()
    if len(poses) > 1:  # the others all start 8-aligned (a pose ends so): one layout for all
        doubles = pose_offset(0)
        block = np.zeros((len(poses) - 1, doubles + 56), dtype=np.uint8)
        block[:, :len(stamped)] = np.frombuffer(stamped, dtype=np.uint8)
        block[:, doubles:] = np.ascontiguousarray(poses[1:], dtype="<f8").view(np.uint8)
        body += block.tobytes()
    return CDR_LE + bytes(body)


def markers_cdr(plan: Plan, header: Header, points, obstacles, step: float) -> bytes:
    """The plan's MarkerArray (markers_skeleton's, with their points), serialized (CDR, as
    rclpy publishes raw). rclpy builds and converts a geometry_msgs/Point object per point
    (about 1.5 us each, 5 ms for a plan at the MOST_POSES cap, and as much again for 100
    polyhedra): here each marker carries one marked point through serialize_message, and that
    point's bytes are replaced by all of the marker's, written from numpy at once. Nothing
    after a marker's points is aligned to more than 4 bytes but the next marker's pose, and a
    point is 24 bytes, so everything after the splice keeps its alignment."""
    markers, arrays = markers_skeleton(plan, header, points, obstacles, step)
    for index, (marker, array) in enumerate(zip(markers, arrays, strict=True)):
        if len(array):
            marker.points = [Point(x=_MARK[0], y=float(index), z=_MARK[1])]
    data = serialize_message(MarkerArray(markers=markers))
    out, done = [], 0
    for index, array in enumerate(arrays):
        if not len(array):
            continue
        mark = data.find(struct.pack("<3d", _MARK[0], float(index), _MARK[1]), done)
        # The sequence's length sits just before the point: the pose is 8-aligned and fixed
        # fields of 49 bytes follow it, so the length is 4 bytes off 8 and needs no padding.
        length_at = mark - 4
        out += [data[done:length_at], struct.pack("<I", len(array)), data[length_at + 4:mark],
                np.ascontiguousarray(array, dtype="<f8").tobytes()]
        done = mark + 24
    return b"".join(out + [data[done:]])


# The marked point's x and z (m): nowhere near a workspace of at most 1000 m.
_MARK = (-7.770001e299, -3.330001e299)


def markers_skeleton(plan: Plan, header: Header, points, obstacles, step: float):
    """(markers, their points as (n, 3) arrays): the markers replacing the previous ones, their
    points left empty: the waypoints (geometry_msgs/Point), the obstacles (needle_msgs/Obstacle)
    and the segments coloured by curvature, sampled every `step` (m), at most MOST_POSES points
    in all (the module docstring). The caller leaves out waypoints and obstacles beyond the
    request limits."""
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    arrays = [np.zeros((0, 3))]
    waypoints = Marker(header=header, ns="waypoints", id=0, type=Marker.SPHERE_LIST)
    waypoints.scale.x = waypoints.scale.y = waypoints.scale.z = 0.0015
    waypoints.color = ColorRGBA(r=0.2, g=0.8, b=0.2, a=1.0)
    waypoints.pose.orientation.w = 1.0
    markers.append(waypoints)
    arrays.append(np.array([(p.x, p.y, p.z) for p in points
                            if all(map(math.isfinite, (p.x, p.y, p.z)))]).reshape(-1, 3))
    solids, outlines = obstacle_points(tuple((v.x, v.y, v.z) for v in obstacle.vertices)
                                       for obstacle in obstacles)
    if len(solids):
        marker = Marker(header=header, ns="obstacles", id=0, type=Marker.TRIANGLE_LIST)
        marker.scale.x = marker.scale.y = marker.scale.z = 1.0
        marker.pose.orientation.w = 1.0
        marker.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.6)
        markers.append(marker)
        arrays.append(solids)
    if len(outlines):
        marker = Marker(header=header, ns="obstacles", id=1, type=Marker.LINE_LIST)
        marker.scale.x = 0.0003
        marker.pose.orientation.w = 1.0
        marker.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=1.0)
        markers.append(marker)
        arrays.append(outlines)
    limit = plan.metrics.max_curvature
    samples = sample_plan(plan.segments, step, MOST_POSES)
    for i, (segment, (positions, _)) in enumerate(zip(plan.segments, samples, strict=True)):
        line = Marker(header=header, ns="segments", id=i, type=Marker.LINE_STRIP)
        line.scale.x = 0.0005
        line.pose.orientation.w = 1.0
        line.color = curvature_colour(segment.curvature, limit)
        markers.append(line)
        arrays.append(positions)
    return markers, arrays
