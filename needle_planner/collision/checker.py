"""Collision checking: does a path keep the margin from every obstacle? Exact, no sampling.

`PlanarChecker` holds the polygons of one plane (a 2D request's, or the sections of a 3D
request's shapes by a leg's bending plane) and answers for pieces (lines and arcs), straight
segments and points, pruning far obstacles with boxes and enclosing circles; it also gives the
offset corners the roadmap routes through. `SpatialChecker` holds a 3D request's shapes and
makes the planar checker of any bending plane.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

from needle_planner.collision.polygon import (
    Point,
    Polygon,
    offset_corners,
    piece_distance,
    point_distance,
    point_segment_distance,
    segment_meets_hull,
    segments_closer_than,
)
from needle_planner.collision.shape import Shape
from needle_planner.geometry.frames import WORLD_PLANE, Frame, Pose2D

# Corners sit this much further out than the margin (relative), so that straight edges between
# them keep the margin despite rounding.
CORNER_SLACK = 1e-6


# Closer than this (m) is touching, whatever rounding says (a line through two corners).
TOUCHING = 1e-12


def keeps_margin(distance: float, margin: float) -> bool:
    """A path keeps the margin when it is at least `margin` away and never touches (m)."""
    return distance > TOUCHING and distance >= margin


@dataclass
class PlanarChecker:
    """The polygons of one plane with the required margin (m), and cached visibility."""

    obstacles: list[Polygon]
    margin: float
    _boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    _visible: dict[tuple[Point, Point], bool] = field(default_factory=dict)
    _corners: dict[float, list[tuple[int, Point, Point, Point]]] = field(default_factory=dict)

    @staticmethod
    def in_world(shapes: list[Shape], margin: float) -> PlanarChecker:
        """The checker of a 2D request: its shapes' sections by the world's xy plane (a
        polygon's is itself)."""
        return PlanarChecker([shape.section(WORLD_PLANE, margin) for shape in shapes], margin)

    def __post_init__(self) -> None:
        m = self.margin
        self._boxes = [
            (x0 - m, y0 - m, x1 + m, y1 + m)
            for x0, y0, x1, y1 in (o.bounding_box() for o in self.obstacles)
        ]

    def near(self, x0: float, y0: float, x1: float, y1: float) -> Iterator[int]:
        for i, (bx0, by0, bx1, by1) in enumerate(self._boxes):
            if x0 <= bx1 and bx0 <= x1 and y0 <= by1 and by0 <= y1:
                yield i

    def visible(self, a: Point, b: Point) -> bool:
        """True when the segment a-b keeps the margin from every obstacle."""
        key = (a, b) if a <= b else (b, a)
        if key not in self._visible:
            box = (min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1]))
            self._visible[key] = all(
                segment_keeps_margin(self.obstacles[i], a, b, self.margin)
                for i in self.near(*box)
            )
        return self._visible[key]

    def free(self, p: Point) -> bool:
        return all(
            keeps_margin(point_distance(self.obstacles[i], p), self.margin)
            for i in self.near(p[0], p[1], p[0], p[1])
        )

    def corners(self, extra: float) -> list[tuple[int, Point, Point, Point]]:
        """(obstacle index, corner, previous corner, next corner) of every offset polygon
        `extra` (m) beyond the margin, for the corners that keep the margin from all obstacles;
        the neighbours along the polygon are for the tangent test. Computed once per offset."""
        if extra not in self._corners:
            reach = self.margin * (1.0 + CORNER_SLACK) + CORNER_SLACK * 1e-3 + extra
            found = []
            for i, o in enumerate(self.obstacles):
                ring = offset_corners(o, reach)
                found += [
                    (i, c, ring[j - 1], ring[(j + 1) % len(ring)])
                    for j, c in enumerate(ring)
                    if self.free(c)
                ]
            self._corners[extra] = found
        return self._corners[extra]

    def keeps_margin_along(self, start: Pose2D, pieces: list[tuple[float, float]]) -> bool:
        """True when consecutive pieces from `start` keep the margin from every obstacle; stops
        at the first piece too close. Exact: an obstacle is skipped only when a lower bound of
        its distance (`_piece_bound`) already keeps the margin."""
        limit = max(self.margin, TOUCHING) * (1.0 + 1e-9) + TOUCHING
        pose = start
        for curvature, length in pieces:
            end = pose.advance(curvature, length)
            # A piece stays within its chord's box grown by the sagitta bound length / 2.
            grow = length / 2.0 if curvature else 0.0
            box = (min(pose.x, end.x) - grow, min(pose.y, end.y) - grow,
                   max(pose.x, end.x) + grow, max(pose.y, end.y) + grow)
            bound = _piece_bound(pose, end, curvature, length)
            for i in self.near(*box):
                obstacle = self.obstacles[i]
                if bound(*obstacle.enclosing_circle) > limit:
                    continue
                if not keeps_margin(piece_distance(obstacle, pose, curvature, length),
                                    self.margin):
                    return False
            pose = end
        return True


def _piece_bound(start: Pose2D, end: Pose2D, curvature: float, length: float):
    """A function of an obstacle's enclosing circle (centre, radius) giving a lower bound of
    the piece's distance to the obstacle: for a line its distance to the centre; for an arc the
    larger of the distance from its middle (every point of it lies within length / 2 of there)
    and the distance from its whole circle, less the radius."""
    if curvature == 0.0:
        a, b = (start.x, start.y), (end.x, end.y)
        return lambda centre, radius: point_segment_distance(centre, a, b) - radius
    middle = start.advance(curvature, length / 2.0)
    r = 1.0 / curvature
    cx, cy = start.x - r * math.sin(start.heading), start.y + r * math.cos(start.heading)
    r = abs(r)
    half = length / 2.0

    def bound(centre: Point, radius: float) -> float:
        from_middle = math.hypot(centre[0] - middle.x, centre[1] - middle.y) - half
        from_circle = abs(math.hypot(centre[0] - cx, centre[1] - cy) - r)
        return max(from_middle, from_circle) - radius

    return bound


def segment_keeps_margin(obstacle: Polygon, a: Point, b: Point, margin: float) -> bool:
    """segment_distance(obstacle, a, b) keeps the margin, stopping at the first edge too close."""
    limit = max(margin, TOUCHING)
    centre, radius = obstacle.enclosing_circle
    if point_segment_distance(centre, a, b) - radius > limit * (1.0 + 1e-9) + TOUCHING:
        return True  # far from every point of the obstacle, rounding included
    if len(obstacle.vertices) >= 3 and segment_meets_hull(obstacle, a, b):
        return False
    return not any(segments_closer_than(a, b, c, d, limit) for c, d in obstacle.edges)


@dataclass(frozen=True)
class SpatialChecker:
    """The shapes of a 3D request with the required margin (m)."""

    shapes: tuple[Shape, ...]
    margin: float

    def section(self, plane: Frame, shapes=None) -> PlanarChecker:
        """The planar checker of a bending plane: the sections of the shapes (all of them, or
        those given) that come within the margin of it, in its x-y coordinates."""
        polygons = []
        for shape in self.shapes if shapes is None else shapes:
            centre, radius = shape.bounding_sphere
            if abs(plane.to_local(centre)[2]) > radius + self.margin:
                continue  # the whole shape is further from the plane than the margin
            section = shape.section(plane, self.margin)
            if section is not None:
                polygons.append(section)
        return PlanarChecker(polygons, self.margin)

    def near_leg(self, start, end, length: float) -> list[Shape]:
        """The shapes that may come within the margin of a leg of `length` (m) from `start` to
        `end` (positions): those meeting the ellipsoid with the leg's ends as foci that holds
        every point of it, grown by the margin."""
        near = []
        for shape in self.shapes:
            centre, radius = shape.bounding_sphere
            if math.dist(centre, start) + math.dist(centre, end) \
                    <= length + 2.0 * (radius + self.margin):
                near.append(shape)
        return near
