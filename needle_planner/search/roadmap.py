"""The roadmap around obstacles (seed II.G, done properly): a visibility graph + A*.

The graph's nodes are the corners of every obstacle's offset polygon (`offset_corners`, at least
the margin away), the leg's start and its goal; an edge is a straight segment that keeps the
margin from every obstacle, tested exactly. A* (Euclidean heuristic) finds the cheapest corner
route for the objective's straight-line estimate, length plus a penalty per corner (each is a
curvature change or two); Yen's algorithm yields the next-best routes in order, so when the
curved path through one route collides the planner tries the next instead of giving up. Edges
are tested lazily and cached, and every step is polynomial in the number of obstacles (the
seed's permutations are factorial).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator

from needle_planner.collision.checker import PlanarChecker
from needle_planner.collision.polygon import Point
from needle_planner.model.objective import Objective


def _route_cost(points: list[Point], objective: Objective) -> float:
    length = sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))
    return objective.route_cost(length, len(points) - 2)


class VisibilityGraph:
    """Corner nodes of all obstacles around a leg from `start` to `goal`."""

    def __init__(self, checker: PlanarChecker, start: Point, goal: Point,
                 extra: float = 0.0, reach: float = math.inf) -> None:
        """Nodes: start, goal and the corners of the obstacles within `reach` (m) of the box
        around start and goal (all obstacles by default)."""
        self.checker = checker
        x0, y0 = min(start[0], goal[0]) - reach, min(start[1], goal[1]) - reach
        x1, y1 = max(start[0], goal[0]) + reach, max(start[1], goal[1]) + reach
        near = set(checker.near(x0, y0, x1, y1))
        corners = [c for c in checker.corners(extra) if c[0] in near]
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
        return self._tangent(u, v) and self.checker.visible(self.nodes[u], self.nodes[v])

    def shortest(
        self, objective: Objective, banned_edges: set[tuple[int, int]], banned_nodes: set[int],
        source: int = 0, prefix_cost: float = 0.0,
    ) -> list[int] | None:
        """A* from `source` to node 1 (the goal) for the route cost; None when unreachable."""
        nodes, goal = self.nodes, self.nodes[1]
        corner_cost = objective.corner_cost

        def heuristic(i: int) -> float:
            return objective.line_cost(math.dist(nodes[i], goal))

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
                total = cost + objective.line_cost(distance) + (corner_cost if v != 1 else 0.0)
                if total < best.get(v, math.inf) and self.checker.visible(nodes[u], nodes[v]):
                    best[v] = total
                    parent[v] = u
                    heapq.heappush(queue, (total + heuristic(v), total, v))
        return None

    def routes(self, objective: Objective, count: int) -> Iterator[list[Point]]:
        """Up to `count` loopless corner routes from start to goal, cheapest first (Yen)."""
        first = self.shortest(objective, set(), set())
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
                root_cost = _route_cost([self.nodes[i] for i in root], objective)
                spur = self.shortest(objective, banned_edges, banned_nodes, root[-1], root_cost)
                if spur is not None:
                    path = root[:-1] + spur
                    if path not in found and all(path != c for _, c in candidates):
                        cost = _route_cost([self.nodes[i] for i in path], objective)
                        heapq.heappush(candidates, (cost, path))
            if not candidates:
                return
            _, path = heapq.heappop(candidates)
            found.append(path)
            yield [self.nodes[i] for i in path]
