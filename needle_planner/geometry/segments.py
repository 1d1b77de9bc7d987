"""Plan segments evaluated straight from the formula of ARCHITECTURE.md (3D rotation matrices):
points, ends and samples. The verifier relies on these sharing nothing with the planner's
chained planar poses (frames.Pose2D.advance)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from needle_planner.geometry.frames import (
    Matrix,
    matmul,
    matrix_to_quaternion,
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


def plan_frame_at(segments, depth: float) -> tuple[tuple[float, float, float], Matrix, int]:
    """Position (m), rotation matrix and segment index at arc length `depth` (m) along a plan's
    segments, held to [0, the plan's length]."""
    start = 0.0
    for i, segment in enumerate(segments):
        if depth <= start + segment.length or i == len(segments) - 1:
            s = min(max(depth - start, 0.0), segment.length)
            rotation = matmul(quaternion_to_matrix(segment.orientation),
                              rot_z(segment.curvature * s))
            return segment_point(segment, s), rotation, i
        start += segment.length
    raise ValueError("segments: a plan with no segments has no frame")


def plan_after(segments, depth: float, tolerance: float = 1e-9) -> tuple:
    """The plan's segments from arc length `depth` (m) on: the one it falls in cut there (with
    no twist: the ribbon is already turned), whole where `depth` is within `tolerance` (m) of
    its start. Empty at or beyond the plan's end."""
    start = 0.0
    for i, segment in enumerate(segments):
        end = start + segment.length
        if depth <= start + tolerance:
            return tuple(segments[i:])
        if depth < end - tolerance:
            position, rotation, _ = plan_frame_at((segment,), depth - start)
            cut = replace(segment, position=position,
                          orientation=matrix_to_quaternion(rotation),
                          length=end - depth, twist=0.0)
            return (cut, *segments[i + 1:])
        start = end
    return ()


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


def sample_plan(segments, step: float, most: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each segment's samples as sample_segment spaces them, at most `step` (m) apart, or, where
    the plan is too long for `most` samples that way, evenly spread along it so that it has at
    most `most` and each segment's ends: whatever a plan's length, what is drawn of it stays
    bounded. Per segment (positions (n, 3) m, orientations (n, 4) quaternions x, y, z, w),
    computed for all samples at once with numpy, from the same segment formula."""
    if not segments:
        return []
    lengths = np.array([seg.length for seg in segments], dtype=float)
    total = float(lengths.sum())
    spacing = max(step, total / most) if math.isfinite(total) else math.inf
    counts = np.maximum(1, np.ceil(lengths / spacing)).astype(int) if math.isfinite(spacing) \
        else np.ones(len(segments), dtype=int)
    each = counts + 1  # samples of each segment, both ends
    owner = np.repeat(np.arange(len(segments)), each)
    within = np.arange(int(each.sum())) - np.repeat(np.cumsum(each) - each, each)
    arc = lengths[owner] * within / counts[owner]
    k = np.array([seg.curvature for seg in segments], dtype=float)[owner]
    turn = k * arc
    straight = k == 0.0
    safe = np.where(straight, 1.0, k)
    local = np.stack([np.where(straight, arc, np.sin(turn) / safe),
                      np.where(straight, 0.0, (1.0 - np.cos(turn)) / safe),
                      np.zeros_like(arc)], axis=1)
    q = np.array([seg.orientation for seg in segments], dtype=float)
    rotations = np.array([quaternion_to_matrix(tuple(row)) for row in q])
    positions = np.array([seg.position for seg in segments], dtype=float)[owner] + \
        np.einsum("nij,nj->ni", rotations[owner], local)
    ax, ay, az, aw = q[owner].T  # q * yaw(turn): the orientation turned about its z
    bz, bw = np.sin(turn / 2.0), np.cos(turn / 2.0)
    orientations = np.stack([ax * bw + ay * bz, -ax * bz + ay * bw, aw * bz + az * bw,
                             aw * bw - az * bz], axis=1)
    bounds = np.cumsum(each)[:-1]
    return list(zip(np.split(positions, bounds), np.split(orientations, bounds), strict=True))
