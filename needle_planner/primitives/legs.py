"""Legs: consecutive constant-curvature pieces from a planar pose, and the tolerances and
mirroring every closed-form construction shares."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from needle_planner.geometry.frames import TAU, Pose2D

# Relative tolerance of the closed-form constructions: far above the 1e-16 rounding of the
# formulas, far below any length that matters (1e-12 of a 10 cm path is 0.1 pm).
EPS = 1e-12
MAX_RADIUS_RATIO = 1e6
# Pieces shorter than this (m) are rounding left-overs (0.001 um): dropped, not planned.
MIN_PIECE = 1e-9


@dataclass(frozen=True)
class Leg:
    """Pieces (curvature 1/m, length m) that take the tip from `start` to `end`."""

    start: Pose2D
    pieces: tuple[tuple[float, float], ...]

    @functools.cached_property
    def end(self) -> Pose2D:
        pose = self.start
        for curvature, length in self.pieces:
            pose = pose.advance(curvature, length)
        return pose

    @property
    def length(self) -> float:
        return sum(length for _, length in self.pieces)


@dataclass(frozen=True)
class NoSolution:
    """Why a primitive has no solution."""

    reason: str


def mirrored_leg(start: Pose2D, side: int, pieces: list[tuple[float, float]]) -> Leg:
    """A leg from mirrored pieces: drop empty pieces, restore the turning side."""
    shortest = max(MIN_PIECE, EPS * max((length for _, length in pieces), default=0.0))
    kept = tuple(
        (side * curvature if curvature else 0.0, length)
        for curvature, length in pieces
        if length > shortest
    )
    return Leg(start, kept)


def mirrored_local(
    pose: Pose2D, point: tuple[float, float], side: int | None = None
) -> tuple[float, float, int]:
    """The point in the pose's frame mirrored so that `side` is +y, and that side.

    `side` is +1 (turn left) or -1 (turn right); by default the point's own side (left when the
    point lies on the tangent line). With a forced side the mirrored y may be negative.
    """
    px, py = pose.to_local(point[0], point[1])
    if side is None:
        side = -1 if py < 0.0 else 1
    return px, side * py, side


def turn_angle(phi: float) -> float:
    """Heading change wrapped to [0, 2 pi); within EPS of 0 or 2 pi it is taken as 0."""
    phi %= TAU
    return 0.0 if phi < EPS or phi > TAU - EPS else phi
