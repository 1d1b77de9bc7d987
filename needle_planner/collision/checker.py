"""Routing around convex obstacles (seed II.G, done properly): visibility graph + A*.

The graph's nodes are the corners of every obstacle's offset polygon (`offset_corners`, at least
the margin away), the leg's start and its goal; an edge is a straight segment that keeps the
margin from every obstacle, tested exactly. A* (Euclidean heuristic) finds the cheapest corner
route for the seed's cost, length plus a penalty per corner (each is a curvature change or two);
Yen's algorithm yields the next-best routes in order, so when the curved path through one route
collides the planner tries the next instead of giving up. Edges are tested lazily and cached,
and every step is polynomial in the number of obstacles (the seed's permutations are factorial).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

from needle_planner.collision.polygon import (
    Obstacle,
    Point,
    offset_corners,
    piece_distance,
    point_distance,
    point_segment_distance,
    segment_meets_hull,
    segments_closer_than,
)
from needle_planner.geometry.frames import Pose2D
from needle_planner.model.objective import CostWeights

# Corners sit this much further out than the margin (relative), so that straight edges between
# them keep the margin despite rounding.
CORNER_SLACK = 1e-6


# Closer than this (m) is touching, whatever rounding says (a line through two corners).
TOUCHING = 1e-12


def keeps_margin(distance: float, margin: float) -> bool:
    """A path keeps the margin when it is at least `margin` away and never touches (m)."""
    return distance > TOUCHING and distance >= margin


@dataclass
class ObstacleField:
    """The obstacles of a request with the required margin (m), and cached visibility."""

    obstacles: list[Obstacle]
    margin: float
    _boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    _visible: dict[tuple[Point, Point], bool] = field(default_factory=dict)
    _corners: dict[float, list[tuple[int, Point, Point, Point]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        m = self.margin
        self._boxes = [
            (x0 - m, y0 - m, x1 + m, y1 + m)
            for x0, y0, x1, y1 in (o.bounding_box() for o in self.obstacles)
        ]

    def _near(self, x0: float, y0: float, x1: float, y1: float) -> Iterator[int]:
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
                for i in self._near(*box)
            )
        return self._visible[key]

    def free(self, p: Point) -> bool:
        return all(
            keeps_margin(point_distance(self.obstacles[i], p), self.margin)
            for i in self._near(p[0], p[1], p[0], p[1])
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
            for i in self._near(*box):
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


def segment_keeps_margin(obstacle: Obstacle, a: Point, b: Point, margin: float) -> bool:
    """segment_distance(obstacle, a, b) keeps the margin, stopping at the first edge too close."""
    limit = max(margin, TOUCHING)
    centre, radius = obstacle.enclosing_circle
    if point_segment_distance(centre, a, b) - radius > limit * (1.0 + 1e-9) + TOUCHING:
        return True  # far from every point of the obstacle, rounding included
    if len(obstacle.vertices) >= 3 and segment_meets_hull(obstacle, a, b):
        return False
    return not any(segments_closer_than(a, b, c, d, limit) for c, d in obstacle.edges)


def _route_cost(points: list[Point], weights: CostWeights) -> float:
    length = sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))
    return weights.insertion_force * length + 2.0 * weights.curvature_change * (len(points) - 2)


class VisibilityGraph:
    """Corner nodes of all obstacles around a leg from `start` to `goal`."""

    def __init__(self, obstacle_field: ObstacleField, start: Point, goal: Point,
                 extra: float = 0.0, reach: float = math.inf) -> None:
        """Nodes: start, goal and the corners of the obstacles within `reach` (m) of the box
        around start and goal (all obstacles by default)."""
        self.field = obstacle_field
        x0, y0 = min(start[0], goal[0]) - reach, min(start[1], goal[1]) - reach
        x1, y1 = max(start[0], goal[0]) + reach, max(start[1], goal[1]) + reach
        near = set(obstacle_field._near(x0, y0, x1, y1))
        corners = [c for c in obstacle_field.corners(extra) if c[0] in near]
        self.nodes: list[Point] = [start, goal] + [c for _, c, _, _ in corners]
        self._neighbours: list[tuple[Point, Point] | None] = [None, None] + [
            (before, after) for _, _, before, after in corners
        ]
        self._adjacent: dict[int, list[tuple[int, float]]] = {}

    def _tangent(self, u: int, v: int) -> bool:
        """The line u - v is tangent to the offset polygon at each end that is a corner (both of
        its neighbours on one side): a shortest route bends only where it wraps an obstacle."""
        a, b = self.nodes[u], self.nodes[v]
        dx, dy = b[0] - a[0], b[1] - a[1]
        for around in (self._neighbours[u], self._neighbours[v]):
            if around is not None:
                (px, py), (qx, qy) = around
                first = dx * (py - a[1]) - dy * (px - a[0])
                if first * (dx * (qy - a[1]) - dy * (qx - a[0])) < 0.0:
                    return False
        return True

    def _steps(self, u: int) -> list[tuple[int, float]]:
        """(v, distance) of the tangent lines from u, computed once per node."""
        if u not in self._adjacent:
            a = self.nodes[u]
            self._adjacent[u] = [
                (v, math.dist(a, b))
                for v, b in enumerate(self.nodes)
                if v != u and self._tangent(u, v)
            ]
        return self._adjacent[u]

    def edge(self, u: int, v: int) -> bool:
        """True when the graph has the edge u - v: a tangent line (`_tangent`) whose segment
        keeps the margin."""
        return self._tangent(u, v) and self.field.visible(self.nodes[u], self.nodes[v])

    def shortest(
        self, weights: CostWeights, banned_edges: set[tuple[int, int]], banned_nodes: set[int],
        source: int = 0, prefix_cost: float = 0.0,
    ) -> list[int] | None:
        """A* from `source` to node 1 (the goal) for the route cost; None when unreachable."""
        nodes, goal = self.nodes, self.nodes[1]
        corner_cost = 2.0 * weights.curvature_change
        force = weights.insertion_force

        def heuristic(i: int) -> float:
            return force * math.dist(nodes[i], goal)

        best = {source: prefix_cost}
        parent: dict[int, int] = {}
        queue = [(prefix_cost + heuristic(source), prefix_cost, source)]
        while queue:
            _, cost, u = heapq.heappop(queue)
            if u == 1:
                path = [u]
                while path[-1] != source:
                    path.append(parent[path[-1]])
                return path[::-1]
            if cost > best.get(u, math.inf):
                continue
            for v, distance in self._steps(u):
                if v in banned_nodes or (u, v) in banned_edges or v == source:
                    continue
                total = cost + force * distance + (corner_cost if v != 1 else 0.0)
                if total < best.get(v, math.inf) and self.field.visible(nodes[u], nodes[v]):
                    best[v] = total
                    parent[v] = u
                    heapq.heappush(queue, (total + heuristic(v), total, v))
        return None

    def routes(self, weights: CostWeights, count: int) -> Iterator[list[Point]]:
        """Up to `count` loopless corner routes from start to goal, cheapest first (Yen)."""
        first = self.shortest(weights, set(), set())
        if first is None:
            return
        found = [first]
        candidates: list[tuple[float, list[int]]] = []
        yield [self.nodes[i] for i in first]
        while len(found) < count:
            last = found[-1]
            for j in range(len(last) - 1):
                root = last[: j + 1]
                banned_edges = {
                    (p[j], p[j + 1]) for p in found if len(p) > j + 1 and p[: j + 1] == root
                }
                banned_nodes = set(root[:-1])
                root_cost = _route_cost([self.nodes[i] for i in root], weights)
                spur = self.shortest(weights, banned_edges, banned_nodes, root[-1], root_cost)
                if spur is not None:
                    path = root[:-1] + spur
                    if path not in found and all(path != c for _, c in candidates):
                        cost = _route_cost([self.nodes[i] for i in path], weights)
                        heapq.heappush(candidates, (cost, path))
            if not candidates:
                return
            _, path = heapq.heappop(candidates)
            found.append(path)
            yield [self.nodes[i] for i in path]
