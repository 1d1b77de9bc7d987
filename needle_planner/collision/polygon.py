"""Convex polygons: the planar search's obstacles (a 2D request's own, or a 3D obstacle's section
by a bending plane). Hulls, exact distances to lines and arcs, offset corners for routing.

A polygon is the convex hull of its vertices. Clearance is the exact Euclidean distance between
a path piece (line segment or circular arc) and the hull, no sampling: the margin inflates a
polygon to its true offset (the hull grown by a disk of radius margin, with rounded corners), and
a piece keeps the margin exactly when its distance is >= margin. A polygon is also a `Shape`
(collision.shape) of a 2D request: it lies in the world's xy plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

from needle_planner.geometry.frames import TAU, WORLD_PLANE, Frame, Pose2D

Point = tuple[float, float]


def convex_hull(points: list[Point]) -> list[Point]:
    """The convex hull, counter-clockwise, without collinear or repeated points (monotone chain).

    One point or two give a degenerate hull of that many points.
    """
    unique = sorted(set(points))
    if len(unique) <= 2:
        return unique

    def cross(o: Point, a: Point, b: Point) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[Point] = []
    for p in unique:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[Point] = []
    for p in reversed(unique):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    return hull if len(hull) >= 2 else unique[:1] + unique[-1:]


@dataclass(frozen=True)
class Polygon:
    """A convex polygon: hull vertices counter-clockwise (m), 1 to n points."""

    vertices: tuple[Point, ...]

    @cached_property
    def edges(self) -> list[tuple[Point, Point]]:
        v = self.vertices
        if len(v) == 1:
            return [(v[0], v[0])]
        if len(v) == 2:
            return [(v[0], v[1])]
        return [(v[i], v[(i + 1) % len(v)]) for i in range(len(v))]

    def contains(self, p: Point) -> bool:
        """True when p lies inside or on the hull (never for a degenerate hull)."""
        v = self.vertices
        if len(v) < 3:
            return False
        for a, b in self.edges:
            if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0.0:
                return False
        return True

    @cached_property
    def enclosing_circle(self) -> tuple[Point, float]:
        """(centre, radius m) of a circle around every vertex: the vertices' mean and the
        largest distance to it. A cheap lower bound: distance(x, obstacle) >=
        distance(x, centre) - radius, for any point set x."""
        n = len(self.vertices)
        centre = (sum(p[0] for p in self.vertices) / n, sum(p[1] for p in self.vertices) / n)
        return centre, max(math.dist(centre, p) for p in self.vertices)

    def bounding_box(self) -> tuple[float, float, float, float]:
        xs = [p[0] for p in self.vertices]
        ys = [p[1] for p in self.vertices]
        return min(xs), min(ys), max(xs), max(ys)

    @staticmethod
    def from_vertices(vertices) -> tuple[Polygon, int]:
        """The hull of (x, y[, z]) vertices (z dropped: a 2D request's lie in z = 0), and how
        many distinct vertices lie inside it rather than on it."""
        points = sorted({(v[0], v[1]) for v in vertices})
        hull = convex_hull(points)
        return Polygon(tuple(hull)), len(points) - len(hull)

    # --- the Shape protocol (collision.shape), for a polygon of a 2D request -----------------
    def distance(self, point) -> float:
        """Exact distance (m) from a point (x, y[, z = 0]) of the plane, 0 inside."""
        return point_distance(self, (point[0], point[1]))

    @cached_property
    def bounding_sphere(self) -> tuple[tuple[float, float, float], float]:
        (cx, cy), radius = self.enclosing_circle
        return (cx, cy, 0.0), radius

    def section(self, plane: Frame, margin: float) -> Polygon | None:
        """In the world's own xy plane (a 2D request's), the polygon itself; in another plane
        the conservative section of the flat polygon (slab_section)."""
        if plane == WORLD_PLANE:
            return self
        return slab_section([(x, y, 0.0) for x, y in self.vertices], plane, margin)


def point_segment_distance(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy)
                                               / length2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def _segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    def orient(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    return ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0


def segment_segment_distance(a: Point, b: Point, c: Point, d: Point) -> float:
    if _segments_cross(a, b, c, d):
        return 0.0
    return min(point_segment_distance(a, c, d), point_segment_distance(b, c, d),
               point_segment_distance(c, a, b), point_segment_distance(d, a, b))


def segments_closer_than(a: Point, b: Point, c: Point, d: Point, limit: float) -> bool:
    """segment_segment_distance(a, b, c, d) < limit, stopping at the first close endpoint."""
    if _segments_cross(a, b, c, d):
        return True
    return (point_segment_distance(a, c, d) < limit or point_segment_distance(b, c, d) < limit
            or point_segment_distance(c, a, b) < limit or point_segment_distance(d, a, b) < limit)


def point_distance(obstacle: Polygon, p: Point) -> float:
    """Distance (m) from a point to the obstacle, 0 inside."""
    if obstacle.contains(p):
        return 0.0
    return min(point_segment_distance(p, a, b) for a, b in obstacle.edges)


def segment_meets_hull(obstacle: Polygon, a: Point, b: Point) -> bool:
    """True when the segment a-b has a point inside or on the hull (Cyrus-Beck clipping
    against every edge's half-plane: robust where the segment runs through corners)."""
    low, high = 0.0, 1.0
    dx, dy = b[0] - a[0], b[1] - a[1]
    for (px, py), (qx, qy) in obstacle.edges:
        nx, ny = -(qy - py), qx - px  # inward normal of a counter-clockwise edge
        value = nx * (a[0] - px) + ny * (a[1] - py)
        rate = nx * dx + ny * dy
        if rate == 0.0:
            if value < 0.0:
                return False
        elif rate > 0.0:
            low = max(low, -value / rate)
        else:
            high = min(high, -value / rate)
        if low > high:
            return False
    return True


def segment_distance(obstacle: Polygon, a: Point, b: Point) -> float:
    """Exact distance (m) between the segment a-b and the obstacle, 0 when they meet."""
    if len(obstacle.vertices) >= 3 and segment_meets_hull(obstacle, a, b):
        return 0.0
    return min(segment_segment_distance(a, b, c, d) for c, d in obstacle.edges)


@dataclass(frozen=True)
class _Circle:
    cx: float
    cy: float
    r: float
    start_angle: float  # angle of the arc's start seen from the centre (rad)
    sweep: float  # signed sweep angle (rad), |sweep| <= 2 pi

    def on_arc(self, angle: float) -> bool:
        if self.sweep >= 0.0:
            return (angle - self.start_angle) % TAU <= self.sweep
        return (self.start_angle - angle) % TAU <= -self.sweep

    def point(self, angle: float) -> Point:
        return (self.cx + self.r * math.cos(angle), self.cy + self.r * math.sin(angle))


def _circle(start: Pose2D, curvature: float, length: float) -> _Circle:
    r = 1.0 / curvature  # signed: centre to the left for positive curvature
    cx = start.x - r * math.sin(start.heading)
    cy = start.y + r * math.cos(start.heading)
    start_angle = math.atan2(start.y - cy, start.x - cx)
    return _Circle(cx, cy, abs(r), start_angle, curvature * length)


def _arc_point_distance(circle: _Circle, p: Point) -> float:
    angle = math.atan2(p[1] - circle.cy, p[0] - circle.cx)
    ends = [circle.point(circle.start_angle), circle.point(circle.start_angle + circle.sweep)]
    best = min(math.dist(p, e) for e in ends)
    if circle.on_arc(angle):
        best = min(best, abs(math.hypot(p[0] - circle.cx, p[1] - circle.cy) - circle.r))
    return best


def _arc_segment_distance(circle: _Circle, a: Point, b: Point) -> float:
    """Exact distance between an arc and a segment: 0 where they meet, else the least of
    endpoint-to-other distances and the circle's closest approach to the segment's line."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    ends = [circle.point(circle.start_angle), circle.point(circle.start_angle + circle.sweep)]
    candidates = [point_segment_distance(e, a, b) for e in ends]
    candidates += [_arc_point_distance(circle, a), _arc_point_distance(circle, b)]
    if length2 > 0.0:
        # Foot of the perpendicular from the centre onto the line a-b.
        t = ((circle.cx - a[0]) * dx + (circle.cy - a[1]) * dy) / length2
        fx, fy = a[0] + t * dx, a[1] + t * dy
        h = math.hypot(circle.cx - fx, circle.cy - fy)
        length = math.sqrt(length2)
        if h <= circle.r:
            # The line meets the circle at foot +- half-chord along the line.
            half = math.sqrt(circle.r * circle.r - h * h) / length
            for s in (t - half, t + half):
                if 0.0 <= s <= 1.0:
                    x, y = a[0] + s * dx, a[1] + s * dy
                    if circle.on_arc(math.atan2(y - circle.cy, x - circle.cx)):
                        return 0.0
        elif 0.0 <= t <= 1.0 and h > 0.0:
            angle = math.atan2(fy - circle.cy, fx - circle.cx)
            if circle.on_arc(angle):
                candidates.append(h - circle.r)
    return min(candidates)


def piece_distance(obstacle: Polygon, start: Pose2D, curvature: float, length: float) -> float:
    """Exact distance (m) between a path piece (line or arc) and the obstacle, 0 when they meet."""
    end = start.advance(curvature, length)
    if curvature == 0.0:
        return segment_distance(obstacle, (start.x, start.y), (end.x, end.y))
    if obstacle.contains((start.x, start.y)) or obstacle.contains((end.x, end.y)):
        return 0.0
    circle = _circle(start, curvature, length)
    return min(_arc_segment_distance(circle, c, d) for c, d in obstacle.edges)


def offset_corners(obstacle: Polygon, margin: float) -> list[Point]:
    """Corners of a polygon that encloses the obstacle's margin offset, each at least `margin`
    from the obstacle: a corner turning by more than 45 degrees is circumscribed with several.

    These are the visibility graph's nodes: a path through them can round the obstacle.
    """
    v = obstacle.vertices
    n = len(v)
    if n == 1:
        directions = [i * TAU / 8 for i in range(8)]
        reach = margin / math.cos(math.pi / 8)
        return [(v[0][0] + reach * math.cos(a), v[0][1] + reach * math.sin(a)) for a in directions]
    corners: list[Point] = []
    for i in range(n):
        p = v[i]
        if n == 2:
            prev_edge = (v[i][0] - v[1 - i][0], v[i][1] - v[1 - i][1])
            out_in = math.atan2(prev_edge[1], prev_edge[0]) - math.pi / 2
            turn = math.pi
        else:
            a, b = v[i - 1], v[(i + 1) % n]
            prev_edge = (p[0] - a[0], p[1] - a[1])
            next_edge = (b[0] - p[0], b[1] - p[1])
            out_in = math.atan2(prev_edge[1], prev_edge[0]) - math.pi / 2  # outward normal
            # Exterior angle in [0, pi) for a convex counter-clockwise corner; a collinear
            # vertex rounds to a tiny negative turn, which is none.
            cross = prev_edge[0] * next_edge[1] - prev_edge[1] * next_edge[0]
            dot = prev_edge[0] * next_edge[0] + prev_edge[1] * next_edge[1]
            turn = max(0.0, math.atan2(cross, dot))
        pieces = max(1, math.ceil(turn / (math.pi / 4)))
        step = turn / pieces
        reach = margin / math.cos(step / 2)
        for j in range(pieces):
            angle = out_in + step * (j + 0.5)
            corners.append((p[0] + reach * math.cos(angle), p[1] + reach * math.sin(angle)))
    return corners


def slab_section(vertices, plane: Frame, margin: float) -> Polygon | None:
    """The convex polygon (in the plane's x-y coordinates, m) onto which every point of the
    convex hull of the 3D `vertices` within `margin` of the plane projects; None when no point
    is that close.

    The part of the hull in the slab |z| <= margin is the hull of its vertices inside the slab
    and of the points where the segments between vertices cross the slab's faces (every vertex
    of the clipped solid is one of those), so its projection is their 2D hull. Keeping the
    margin from this polygon in the plane keeps it from the solid in 3D (a point of the solid
    within the margin of a point of the plane lies in the slab and projects within the margin
    of it): the section is conservative, never optimistic.
    """
    local = [plane.to_local(v) for v in vertices]
    points = [(x, y) for x, y, z in local if -margin <= z <= margin]
    for i, (xa, ya, za) in enumerate(local):
        for xb, yb, zb in local[i + 1:]:
            for level in (-margin, margin):
                if (za - level) * (zb - level) < 0.0:
                    s = (level - za) / (zb - za)
                    points.append((xa + s * (xb - xa), ya + s * (yb - ya)))
    return Polygon(tuple(convex_hull(points))) if points else None
