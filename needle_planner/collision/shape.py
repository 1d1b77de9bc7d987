"""The obstacle shapes of a request, behind one protocol.

A request's obstacles are convex vertex sets (ARCHITECTURE.md): polygons in a 2D request,
polyhedra in a 3D one. Whatever its kind, a shape offers the planner what it needs: the exact
distance from a point (the entry and waypoints must keep the margin), a bounding sphere (a cheap
lower bound of its distance to anything), and its section by a plane, a convex polygon in the
plane's coordinates that is conservative within the margin. The planar search (collision.checker
and search.roadmap) works on those polygons only, so a new kind of shape needs these three and
nothing else of the search. The verifier measures clearance with code of its own
(needle_planner.verify.clearance).
"""

from __future__ import annotations

from typing import Protocol

from needle_planner.collision.polygon import Polygon
from needle_planner.collision.polyhedron import polyhedron_hull
from needle_planner.geometry.frames import Frame
from needle_planner.model.plan import InputError, PlanRequest, Vector3


class Shape(Protocol):
    """A convex obstacle (SI units: m)."""

    def distance(self, point: Vector3) -> float:
        """Exact distance from a point, 0 inside."""

    @property
    def bounding_sphere(self) -> tuple[Vector3, float]:
        """(centre, radius): every point of the shape lies within radius of the centre."""

    def section(self, plane: Frame, margin: float) -> Polygon | None:
        """The convex polygon, in the plane's x-y coordinates, onto which every point of the
        shape within `margin` of the plane projects; None when none is that close."""


def shapes_of(request: PlanRequest) -> tuple[list[Shape], list[str]]:
    """The request's obstacles as shapes (polygons in 2D, polyhedra in 3D), and notes where a
    polygon is the hull of fewer vertices than given; InputError naming a 3D obstacle whose
    vertices span no volume."""
    shapes, notes = [], []
    for j, vertices in enumerate(request.obstacles):
        if request.dimensions == 2:
            polygon, inside = Polygon.from_vertices(vertices)
            if inside:
                notes.append(
                    f"obstacles[{j}]: taken as the convex hull of its vertices "
                    f"({inside} of {len(polygon.vertices) + inside} lie inside it)")
            shapes.append(polygon)
        else:
            try:
                shapes.append(polyhedron_hull(vertices))
            except ValueError as error:
                raise InputError(f"obstacles[{j}].vertices: {error}") from None
    return shapes, notes
