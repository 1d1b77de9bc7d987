"""The point of a plan segment nearest a given point, from the segment formula alone."""

from __future__ import annotations

import math

from needle_planner.geometry.frames import quaternion_to_matrix
from needle_planner.geometry.segments import segment_point
from needle_planner.model.plan import Segment


def closest_arc_length(segment: Segment, point, s_from: float = 0.0) -> tuple[float, float]:
    """(distance m, arc length m) of the segment's point in [s_from, length] nearest `point`."""
    rotation = quaternion_to_matrix(segment.orientation)
    rel = [p - q for p, q in zip(point, segment.position, strict=True)]
    local = [sum(rotation[k][i] * rel[k] for k in range(3)) for i in range(3)]
    k = segment.curvature
    candidates = [s_from, segment.length]
    if k == 0.0:
        candidates.append(local[0])
    else:
        # Angle of the point about the circle's centre (0, 1/k), in the direction of travel.
        theta = math.atan2(local[0] * k, -(local[1] - 1.0 / k) * k)
        period = 2.0 * math.pi / abs(k)
        candidates.append((theta / k) % period)
    best = None
    for s in candidates:
        if s_from <= s <= segment.length:
            distance = math.dist(segment_point(segment, s), point)
            if best is None or distance < best[0]:
                best = (distance, s)
    return best
