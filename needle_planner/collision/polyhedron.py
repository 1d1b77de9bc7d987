"""Convex polyhedra: a 3D request's obstacles (a `Shape`, collision.shape). Hulls, exact point
distances, and sections by a bending plane.

A 3D obstacle is the convex hull of its vertices (scipy's Qhull gives the triangle facets). Its
distance to a point is exact: zero inside (every facet's half-space), else the least distance to
a facet triangle, in closed form. A leg lies in one bending plane, where the planar search runs
on the polyhedron's section (polygon.slab_section): the polygon that every point of the
polyhedron within the margin of the plane projects into, conservative, never optimistic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from needle_planner.collision.polygon import Polygon, slab_section
from needle_planner.geometry.frames import Frame, cross, dot, sub

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class Polyhedron:
    """A convex polyhedron: hull vertices (m) and facet triangles (vertex index triples)."""

    vertices: tuple[Vector3, ...]
    triangles: tuple[tuple[int, int, int], ...]
    planes: tuple[tuple[float, float, float, float], ...]  # unit outward normal n, offset d
    centre: Vector3
    radius: float  # every vertex within this of the centre (m)

    def contains(self, p: Vector3) -> bool:
        return all(a * p[0] + b * p[1] + c * p[2] + d <= 0.0 for a, b, c, d in self.planes)

    # --- the Shape protocol -----------------------------------------------------------------
    def distance(self, point: Vector3) -> float:
        """Exact distance (m) from a point to the polyhedron, 0 inside."""
        return point_distance_3d(self, point)

    @property
    def bounding_sphere(self) -> tuple[Vector3, float]:
        return self.centre, self.radius

    def section(self, plane: Frame, margin: float) -> Polygon | None:
        """The conservative section by the plane, within `margin` of it (slab_section)."""
        return slab_section(self.vertices, plane, margin)


def polyhedron_hull(vertices) -> Polyhedron:
    """The convex hull of 3D points; ValueError when they span no volume (coplanar, or fewer
    than four)."""
    points = np.array(sorted({tuple(map(float, v)) for v in vertices}), dtype=float)
    if len(points) < 4:
        raise ValueError(f"{len(points)} distinct vertices span no volume; a solid needs 4")
    try:
        hull = ConvexHull(points)
    except QhullError:
        raise ValueError("the vertices are coplanar (or collinear): they span no volume") from None
    used = sorted(set(int(i) for i in hull.vertices))
    index = {old: new for new, old in enumerate(used)}
    kept = tuple(tuple(points[i]) for i in used)
    centre = tuple(float(c) for c in np.mean([points[i] for i in used], axis=0))
    return Polyhedron(
        vertices=tuple(tuple(float(c) for c in v) for v in kept),
        triangles=tuple(tuple(index[int(i)] for i in simplex) for simplex in hull.simplices),
        planes=tuple(tuple(float(c) for c in equation) for equation in hull.equations),
        centre=centre,
        radius=max(math.dist(centre, v) for v in kept),
    )


def _point_segment_distance(p, a, b) -> float:
    ab, ap = sub(b, a), sub(p, a)
    length2 = dot(ab, ab)
    t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, dot(ap, ab) / length2))
    return math.dist(p, (a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]))


def point_triangle_distance(p, a, b, c) -> float:
    """Exact distance (m) from a point to a triangle: to its plane when the foot of the
    perpendicular lies inside it, else to the nearest edge."""
    normal = cross(sub(b, a), sub(c, a))
    n2 = dot(normal, normal)
    if n2 > 0.0:
        inside = all(
            dot(cross(sub(q, o), sub(p, o)), normal) >= 0.0
            for o, q in ((a, b), (b, c), (c, a))
        )
        if inside:
            return abs(dot(sub(p, a), normal)) / math.sqrt(n2)
    return min(_point_segment_distance(p, a, b), _point_segment_distance(p, b, c),
               _point_segment_distance(p, c, a))


def point_distance_3d(polyhedron: Polyhedron, p: Vector3) -> float:
    """Exact distance (m) from a point to the polyhedron, 0 inside."""
    if polyhedron.contains(p):
        return 0.0
    v = polyhedron.vertices
    return min(point_triangle_distance(p, v[i], v[j], v[k]) for i, j, k in polyhedron.triangles)
