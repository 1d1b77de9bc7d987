"""Poses and frames of the needle tip (SI units: m, rad, 1/m): planar poses, 3D frames,
quaternions, rotation matrices and 3-vectors.

A tip frame has x along the tangent, y toward the side positive curvature bends to, z = x × y
(ARCHITECTURE.md). Advancing along a constant-curvature piece of curvature k and length L is

    p(s) = p0 + R0 · [sin(k s)/k, (1 - cos(k s))/k, 0],   R(s) = R0 · Rz(k s),   0 <= s <= L

In 2D the tip frame's z axis is world-up, so a planar pose is a position and a heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TAU = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Angle in rad wrapped to [-pi, pi)."""
    return (angle + math.pi) % TAU - math.pi


def sinc_terms(curvature: float, length: float) -> tuple[float, float]:
    """Local displacement [sin(k s)/k, (1 - cos(k s))/k] of a segment, exact for k -> 0 (m)."""
    phi = curvature * length
    if abs(phi) < 1e-8:
        # Taylor series; the error is below 1e-24 of the length.
        return length * (1.0 - phi * phi / 6.0), length * phi / 2.0
    return math.sin(phi) / curvature, 2.0 * math.sin(phi / 2.0) ** 2 / curvature


@dataclass(frozen=True)
class Pose2D:
    """A planar tip pose: position (m) and heading of the tangent (rad, CCW from +x)."""

    x: float
    y: float
    heading: float

    def advance(self, curvature: float, length: float) -> Pose2D:
        """The pose after travelling `length` (m) along a segment of `curvature` (1/m)."""
        along, side = sinc_terms(curvature, length)
        c, s = math.cos(self.heading), math.sin(self.heading)
        return Pose2D(
            self.x + c * along - s * side,
            self.y + s * along + c * side,
            self.heading + curvature * length,
        )

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        """World point (m) in this pose's frame: x along the tangent, y to the left."""
        dx, dy = x - self.x, y - self.y
        c, s = math.cos(self.heading), math.sin(self.heading)
        return c * dx + s * dy, -s * dx + c * dy


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by `yaw` (rad) about +z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


Matrix = list[list[float]]


def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a * b of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quaternion_to_matrix(q: tuple[float, float, float, float]) -> list[list[float]]:
    """Rotation matrix (rows) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def matmul(a: Matrix, b: Matrix) -> Matrix:
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def rot_x(angle: float) -> Matrix:
    c, s = math.cos(angle), math.sin(angle)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


def rot_z(angle: float) -> Matrix:
    c, s = math.cos(angle), math.sin(angle)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def rotate(m: Matrix, v: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def sub(a, b) -> tuple[float, float, float]:
    """a - b for 3-vectors."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def unit_vector(vector) -> tuple[float, ...]:
    """A finite, non-zero `vector` scaled to length 1. Divided first by its largest component,
    it neither overflows nor underflows where the sum of squares would ([1e308, 1e308],
    [1e-300, 0]), nor loses the precision of a subnormal one ([5e-324, 5e-324])."""
    largest = max(abs(c) for c in vector)
    scaled = [c / largest for c in vector]
    norm = math.hypot(*scaled)
    return tuple(c / norm for c in scaled)


def entry_frame(direction: tuple[float, float, float]) -> Matrix:
    """The tip frame at the entry (columns: tangent x, bending side y, normal z in world axes).

    x is the entry direction; z is world-up (+z) made perpendicular to x, so y = z × x lies in
    the horizontal plane, and a 2D scenario's frame is a rotation about +z. When the direction
    is vertical, z is world +x made perpendicular instead. The plan's first twist turns the
    ribbon from this frame.
    """
    x = unit_vector(direction)
    up = (0.0, 0.0, 1.0) if abs(x[2]) < 1.0 - 1e-9 else (1.0, 0.0, 0.0)
    along = sum(u * c for u, c in zip(up, x, strict=True))
    z = [u - along * c for u, c in zip(up, x, strict=True)]
    zn = math.sqrt(sum(c * c for c in z))
    z = [c / zn for c in z]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    return [[x[i], y[i], z[i]] for i in range(3)]


def exp_rotation(vector) -> Matrix:
    """The rotation matrix of a rotation vector (rad; its direction the axis): Rodrigues'
    formula, to first order below 1e-12 rad."""
    angle = math.sqrt(sum(c * c for c in vector))
    if angle < 1e-12:
        x, y, z = vector
        return [[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]]
    x, y, z = (c / angle for c in vector)
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return [[c + x * x * t, x * y * t - z * s, x * z * t + y * s],
            [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
            [z * x * t - y * s, z * y * t + x * s, c + z * z * t]]


def log_rotation(m: Matrix) -> tuple[float, float, float]:
    """The rotation vector (rad) of a rotation matrix (rows): the inverse of exp_rotation, for
    angles up to pi (the axis of a half turn taken from the matrix's symmetric part)."""
    cosine = max(-1.0, min(1.0, (m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0))
    angle = math.acos(cosine)
    skew = (m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1])
    if angle < 1e-6:
        return tuple(c / 2.0 for c in skew)
    if math.pi - angle < 1e-6:  # R = 2 a a^T - I: the axis a from the column of (R + I) / 2
        i = max(range(3), key=lambda j: m[j][j])
        column = [(m[j][i] + (1.0 if j == i else 0.0)) / 2.0 for j in range(3)]
        axis = [c / math.sqrt(column[i]) for c in column]
        if sum(a * c for a, c in zip(axis, skew, strict=True)) < 0.0:
            axis = [-c for c in axis]
        return tuple(angle * c for c in axis)
    scale = angle / (2.0 * math.sin(angle))
    return tuple(scale * c for c in skew)


def start_frame(direction, orientation=None) -> Matrix:
    """The tip frame a plan starts from: the rotation of the unit quaternion `orientation`
    (x, y, z, w; its x axis along `direction`) when given, as for a plan from a measured tip
    pose, else the entry frame of `direction`."""
    if orientation is None:
        return entry_frame(direction)
    return quaternion_to_matrix(orientation)


def matrix_to_quaternion(m: Matrix) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w, w >= 0) of a rotation matrix (rows), Shepperd's method."""
    trace = m[0][0] + m[1][1] + m[2][2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, s / 4.0)
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2])
        q = (s / 4.0, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s, (m[2][1] - m[1][2]) / s)
    elif m[1][1] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2])
        q = ((m[0][1] + m[1][0]) / s, s / 4.0, (m[1][2] + m[2][1]) / s, (m[0][2] - m[2][0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1])
        q = ((m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, s / 4.0, (m[1][0] - m[0][1]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[3] < 0.0 else 1.0
    return tuple(sign * c / norm for c in q)


@dataclass(frozen=True)
class Frame:
    """A 3D tip pose: position (m) and rotation (rows; columns are the tip's x, y, z axes)."""

    position: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...]

    @staticmethod
    def of(position, rotation: Matrix) -> Frame:
        return Frame(tuple(position), tuple(tuple(row) for row in rotation))

    def axis(self, i: int) -> tuple[float, float, float]:
        return tuple(self.rotation[r][i] for r in range(3))

    def advance(self, curvature: float, length: float) -> Frame:
        """The frame after a segment in its x-y plane (ARCHITECTURE.md formula)."""
        along, side = sinc_terms(curvature, length)
        offset = rotate(self.rotation, (along, side, 0.0))
        return Frame.of(
            [p + o for p, o in zip(self.position, offset, strict=True)],
            matmul(self.rotation, rot_z(curvature * length)),
        )

    def twisted(self, twist: float) -> Frame:
        """The frame turned by `twist` (rad) about its tangent: R · Rx(twist)."""
        return Frame.of(self.position, matmul(self.rotation, rot_x(twist)))

    def to_local(self, point) -> tuple[float, float, float]:
        """A world point (m) in this frame's coordinates."""
        rel = [p - q for p, q in zip(point, self.position, strict=True)]
        return tuple(sum(self.rotation[r][i] * rel[r] for r in range(3)) for i in range(3))


# The world's own frame: a 2D request's plane.
WORLD_PLANE = Frame((0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
