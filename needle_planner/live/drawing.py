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
    vertices ((x, y, z) tuples, m): two drawn objects for all obstacles (the RViz markers)."""
    meshes, outlines = obstacle_meshes(vertex_sets)
    solids = [corners[triangles.reshape(-1)] for corners, triangles in meshes]
    return np.concatenate([np.zeros((0, 3)), *solids]), outlines


def obstacle_meshes(vertex_sets) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """(each polyhedron's hull as (corners (n, 3), triangles (m, 3) indices into them); the
    ends of every other obstacle's hull outline edges, 2 rows per edge): a mesh names each
    corner once (the Foxglove scene sends indices, not 3 points per triangle)."""
    meshes, outlines = [], [np.zeros((0, 3))]
    for vertices in vertex_sets:
        vertices = tuple(tuple(v) for v in vertices)
        solid = _hull(vertices) if any(v[2] != 0.0 for v in vertices) else None
        if solid is not None:
            meshes.append((solid[0], solid[1]))
            continue
        outlines.append(_outline_edges(vertices))
    return meshes, np.concatenate(outlines)


# Directions (unit vectors) a planar obstacle's vertices are moved along to draw the margin
# about it: 16, so that the drawn ring (the hull of the moved points, each exactly `margin`
# from its vertex) is short of the margin by at most margin * (1 - cos(pi / 16)), 2 %.
PLANAR_DIRECTIONS = tuple((math.cos(2 * math.pi * i / 16), math.sin(2 * math.pi * i / 16), 0.0)
                          for i in range(16))


def margin_meshes(vertex_sets, margin: float) -> tuple[list, np.ndarray]:
    """obstacle_meshes of each obstacle grown by `margin` (m), the clearance a plan keeps: a
    polygon's vertices moved along PLANAR_DIRECTIONS; a polyhedron's hull faces pushed out by
    the margin along their normals (each face's corners moved so): exact on the faces, its
    edges and corners cut flat. Every drawn point is exactly `margin` from the obstacle, so
    the drawing lies within the margin and reaches it. Nothing for a zero margin."""
    if not margin > 0.0:
        return [], np.zeros((0, 3))
    grown = []
    for vertices in vertex_sets:
        vertices = tuple(tuple(v) for v in vertices)
        solid = _hull(vertices) if any(v[2] != 0.0 for v in vertices) else None
        if solid is None:
            grown.append(tuple(tuple(c + margin * d for c, d in zip(v, direction, strict=True))
                               for v in vertices for direction in PLANAR_DIRECTIONS))
            continue
        corners, triangles, normals = solid
        pushed = corners[triangles] + margin * normals[:, None, :]
        grown.append(tuple(map(tuple, pushed.reshape(-1, 3).tolist())))
    return obstacle_meshes(grown)


def _outline_edges(vertices) -> np.ndarray:
    """The ends of a planar vertex set's hull edges, 2 rows per edge (z = 0)."""
    polygon, _ = Polygon.from_vertices(vertices)
    ring = [(x, y, 0.0) for x, y in polygon.vertices]
    return np.array([end for edge in zip(ring, ring[1:] + ring[:1], strict=True)
                     for end in edge], dtype=float).reshape(-1, 3)


@functools.lru_cache(maxsize=512)
def _hull(vertices) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """A polyhedron's hull as (corners (n, 3), triangles (m, 3) indices, each triangle's unit
    outward normal (m, 3)), None when flat; kept for the obstacles of the latest requests and
    their margins (they rarely change between plans, and 100 hulls took most of the markers'
    time)."""
    try:
        solid = polyhedron_hull(vertices)
    except ValueError:
        return None
    found = (np.array(solid.vertices, dtype=float), np.array(solid.triangles, dtype=int),
             np.array([plane[:3] for plane in solid.planes], dtype=float))
    for array in found:
        array.flags.writeable = False  # shared by every call that hits the cache
    return found


def clear_hull_cache() -> None:
    """Forget the hulls kept (bench/: the time of new obstacles)."""
    _hull.cache_clear()
