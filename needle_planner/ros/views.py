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
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from needle_planner.collision.polygon import Polygon
from needle_planner.collision.polyhedron import polyhedron_hull
from needle_planner.geometry.segments import sample_plan
from needle_planner.model.plan import Plan
from needle_planner.ros.convert import point_msg

CDR_LE = b"\x00\x01\x00\x00"  # the encapsulation header of little-endian CDR


def curvature_colour(curvature: float, limit: float) -> ColorRGBA:
    """Blue for the most negative curvature, grey for straight, red for the most positive."""
    t = max(-1.0, min(1.0, curvature / limit)) if limit > 0.0 else 0.0
    if t >= 0.0:
        return ColorRGBA(r=0.7 + 0.3 * t, g=0.7 * (1.0 - t), b=0.7 * (1.0 - t), a=1.0)
    return ColorRGBA(r=0.7 * (1.0 + t), g=0.7 * (1.0 + t), b=0.7 - 0.3 * t, a=1.0)


# Most poses of a plan's path (and points of its segment markers), each segment's ends aside.
MOST_POSES = 4000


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


def markers_msg(plan: Plan, header: Header, points, obstacles, step: float) -> MarkerArray:
    """Markers replacing the previous ones: the waypoints (geometry_msgs/Point), the obstacles
    (needle_msgs/Obstacle) and the segments coloured by curvature, sampled every `step` (m),
    at most MOST_POSES points in all (the module docstring). The caller leaves out waypoints
    and obstacles beyond the request limits."""
    markers = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])
    waypoints = Marker(header=header, ns="waypoints", id=0, type=Marker.SPHERE_LIST)
    waypoints.scale.x = waypoints.scale.y = waypoints.scale.z = 0.0015
    waypoints.color = ColorRGBA(r=0.2, g=0.8, b=0.2, a=1.0)
    waypoints.points = [p for p in points if all(map(math.isfinite, (p.x, p.y, p.z)))]
    waypoints.pose.orientation.w = 1.0
    markers.markers.append(waypoints)
    for j, obstacle in enumerate(obstacles):
        markers.markers.append(obstacle_marker(header, j, obstacle))
    limit = plan.metrics.max_curvature
    samples = sample_plan(plan.segments, step, MOST_POSES)
    for i, (segment, (positions, _)) in enumerate(zip(plan.segments, samples, strict=True)):
        line = Marker(header=header, ns="segments", id=i, type=Marker.LINE_STRIP)
        line.scale.x = 0.0005
        line.pose.orientation.w = 1.0
        line.color = curvature_colour(segment.curvature, limit)
        line.points = [Point(x=x, y=y, z=z) for x, y, z in positions.tolist()]
        markers.markers.append(line)
    return markers


def obstacle_marker(header: Header, j: int, obstacle) -> Marker:
    """A polyhedron's hull as triangles (3D), else a polygon's hull outline in its plane."""
    vertices = [(v.x, v.y, v.z) for v in obstacle.vertices]
    if any(z != 0.0 for _, _, z in vertices):
        try:
            solid = polyhedron_hull(vertices)
        except ValueError:
            solid = None
        if solid is not None:
            marker = Marker(header=header, ns="obstacles", id=j, type=Marker.TRIANGLE_LIST)
            marker.scale.x = marker.scale.y = marker.scale.z = 1.0
            marker.pose.orientation.w = 1.0
            marker.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.6)
            marker.points = [point_msg(solid.vertices[i]) for tri in solid.triangles for i in tri]
            return marker
    outline = Marker(header=header, ns="obstacles", id=j, type=Marker.LINE_STRIP)
    outline.scale.x = 0.0003
    outline.pose.orientation.w = 1.0
    outline.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=1.0)
    polygon, _ = Polygon.from_vertices(vertices)
    ring = list(polygon.vertices)
    outline.points = [point_msg((x, y, 0.0)) for x, y in ring + ring[:1]]
    return outline
