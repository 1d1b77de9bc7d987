"""Plan segments evaluated straight from the formula of ARCHITECTURE.md (3D rotation matrices):
points, ends and samples. The verifier relies on these sharing nothing with the planner's
chained planar poses (frames.Pose2D.advance)."""

from __future__ import annotations

import math

from needle_planner.geometry.frames import (
    Matrix,
    matmul,
    quaternion_multiply,
    quaternion_to_matrix,
    rot_z,
    rotate,
    yaw_quaternion,
)


def segment_point(segment, s: float) -> tuple[float, float, float]:
    """Position (m) at arc length s (m) along a segment (model.plan.Segment), straight from the
    formula of ARCHITECTURE.md; the verifier relies on it sharing nothing with Pose2D.advance."""
    k = segment.curvature
    local = (s, 0.0, 0.0) if k == 0.0 else (math.sin(k * s) / k, (1.0 - math.cos(k * s)) / k, 0.0)
    offset = rotate(quaternion_to_matrix(segment.orientation), local)
    return tuple(p + o for p, o in zip(segment.position, offset, strict=True))


def segment_end(segment) -> tuple[tuple[float, float, float], Matrix]:
    """Position (m) and rotation matrix at the end of the segment."""
    rotation = matmul(
        quaternion_to_matrix(segment.orientation), rot_z(segment.curvature * segment.length)
    )
    return segment_point(segment, segment.length), rotation


def sample_segment(segment, step: float) -> list[tuple[tuple[float, float, float], tuple]]:
    """(position m, orientation quaternion) at most `step` (m) apart along a segment, both ends
    included."""
    count = max(1, math.ceil(segment.length / step)) if math.isfinite(step) else 1
    samples = []
    for i in range(count + 1):
        s = segment.length * i / count
        samples.append(
            (
                segment_point(segment, s),
                quaternion_multiply(segment.orientation, yaw_quaternion(segment.curvature * s)),
            )
        )
    return samples


def sample_plan(segments, step: float, most: int) -> list[list[tuple[tuple[float, float, float],
                                                                 tuple]]]:
    """Each segment's samples (sample_segment) at most `step` (m) apart, or, where the plan is
    too long for `most` samples that way, evenly spread along it so that it has at most `most`
    and each segment's ends: whatever a plan's length, what is drawn of it stays bounded."""
    total = sum(segment.length for segment in segments)
    spacing = max(step, total / most) if math.isfinite(total) else math.inf
    return [sample_segment(segment, spacing) for segment in segments]
