"""How every view draws a plan's surroundings (the RViz markers of ros/views.py and the
Foxglove scene of live/scene.py): the curvature colours, the obstacles' solids and outlines,
and the margin kept around them. Plain numpy: no ROS, no Foxglove.

A plan's own samples come from geometry.segments.sample_plan, at most MOST_POSES of them
(each segment's ends aside), whatever the plan's length.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from needle_planner.collision.polygon import Polygon
from needle_planner.collision.polyhedron import polyhedron_hull

# Most poses of a plan's path (and points of its drawn segments), each segment's ends aside.
MOST_POSES = 4000

Rgba = tuple[float, float, float, float]


def curvature_rgba(curvature: float, limit: float) -> Rgba:
    """Blue for the most negative curvature, grey for straight, red for the most positive
    (`limit`: the curvature drawn fully saturated, 1/m)."""
    t = max(-1.0, min(1.0, curvature / limit)) if limit > 0.0 else 0.0
    if t >= 0.0:
        return (0.7 + 0.3 * t, 0.7 * (1.0 - t), 0.7 * (1.0 - t), 1.0)
    return (0.7 * (1.0 + t), 0.7 * (1.0 + t), 0.7 - 0.3 * t, 1.0)


def obstacle_points(vertex_sets) -> tuple[np.ndarray, np.ndarray]:
    """(the corners of every polyhedron's hull triangles, 3 rows per triangle; the ends of every
    other obstacle's hull outline edges in its plane, 2 rows per edge), from each obstacle's
    vertices ((x, y, z) tuples, m): two drawn objects for all obstacles."""
    solids, outlines = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for vertices in vertex_sets:
        vertices = tuple(tuple(v) for v in vertices)
        triangles = _hull_triangles(vertices) if any(v[2] != 0.0 for v in vertices) else None
        if triangles is not None:
            solids.append(triangles)
            continue
        outlines.append(_outline_edges(vertices))
    return np.concatenate(solids), np.concatenate(outlines)


# Directions (unit vectors) a vertex is moved along to draw the margin about an obstacle: the
# hull of every vertex so moved lies within the margin (each moved point is exactly `margin`
# from the vertex) and reaches it at every moved point; 16 in a plane (the drawn ring is short
# of the margin by at most margin * (1 - cos(pi / 16)), 2 %), 26 in space (the cube's faces,
# edges and corners).
PLANAR_DIRECTIONS = tuple((math.cos(2 * math.pi * i / 16), math.sin(2 * math.pi * i / 16), 0.0)
                          for i in range(16))
SPATIAL_DIRECTIONS = tuple(
    tuple(c / math.sqrt(x * x + y * y + z * z) for c in (x, y, z))
    for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0))


def margin_points(vertex_sets, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """obstacle_points of each obstacle grown by `margin` (m) (see the directions above): the
    clearance a plan keeps, drawn about the obstacles. Empty arrays for a zero margin."""
    if not margin > 0.0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    grown = []
    for vertices in vertex_sets:
        vertices = tuple(tuple(v) for v in vertices)
        spatial = any(v[2] != 0.0 for v in vertices)
        directions = SPATIAL_DIRECTIONS if spatial else PLANAR_DIRECTIONS
        grown.append(tuple(tuple(c + margin * d for c, d in zip(v, direction, strict=True))
                           for v in vertices for direction in directions))
    return obstacle_points(grown)


def _outline_edges(vertices) -> np.ndarray:
    """The ends of a planar vertex set's hull edges, 2 rows per edge (z = 0)."""
    polygon, _ = Polygon.from_vertices(vertices)
    ring = [(x, y, 0.0) for x, y in polygon.vertices]
    return np.array([end for edge in zip(ring, ring[1:] + ring[:1], strict=True)
                     for end in edge], dtype=float).reshape(-1, 3)


@functools.lru_cache(maxsize=256)
def _hull_triangles(vertices) -> np.ndarray | None:
    """A polyhedron's hull triangles' corners (3 rows per triangle), None when flat; kept for
    the obstacles of the latest requests (they rarely change between plans, and 100 hulls
    took most of the markers' time)."""
    try:
        solid = polyhedron_hull(vertices)
    except ValueError:
        return None
    corners = np.array(solid.vertices, dtype=float)
    triangles = corners[np.array(solid.triangles, dtype=int).reshape(-1)]
    triangles.flags.writeable = False  # shared by every call that hits the cache
    return triangles
