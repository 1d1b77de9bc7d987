"""The verifier's own clearance: how far a plan's segments stay from the request's obstacles.

Written apart from the planner's collision code (needle_planner.collision), which it must not
share: a defect there has to show here, not repeat. Hulls come from Qhull (scipy) directly;
distances are computed in their own way:

- 2D, exact: each segment as complex numbers (a line a -> b, or an arc about a centre), against
  the edges of each obstacle's hull. The least distance between an arc and an edge lies at an
  end of one of them, or where the radius toward the edge's line is perpendicular to it (only
  when that line misses the circle); crossing the hull is distance 0.
- 3D, proven bounds: the exact distance from a point to a polyhedron (0 inside every facet's
  half-space, else the nearest of the facet triangles facing the point, by the barycentric
  regions of its closest point), minimised along each segment by branch and bound. An
  interval's lower bound comes from its middle point p, where the distance is d and g the unit
  direction from the nearest point to p: the distance to a convex solid is convex, so at any
  point q it is at least d + g.(q - p); along an arc of curvature k with tangent t and normal n
  at p, g.(q - p) >= -(h |g.t| + h^2 |k| |g.n| / 2) within h of arc length. Where g is not yet
  across the path the plain 1-Lipschitz bound d - h is the better one; near a clearance minimum
  g is across it and the bound closes quadratically.

Units: m.
"""

from __future__ import annotations

import cmath
import functools
import heapq
import math

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from needle_planner.geometry.frames import quaternion_to_matrix
from needle_planner.geometry.segments import segment_point
from needle_planner.model.plan import PlanRequest
from needle_planner.verify.nearest import closest_arc_length

# Branch and bound gives up refining a segment's clearance after this many evaluations.
MAX_EVALUATIONS = 20000
# Tolerance (m) of the plan's 3D clearance metric: the least distance found, at most this above
# the true least distance (proven by the bound).
METRIC_TOLERANCE = 1e-5
# Allowance (m) for rounding in a lower bound of the 3D branch and bound.
ROUNDING = 1e-12


def plan_clearance(segments, request: PlanRequest) -> float | None:
    """The plan's least distance (m) from any obstacle (within METRIC_TOLERANCE in 3D); None
    without obstacles."""
    if not request.obstacles:
        return None
    best = [math.inf]
    for _, _, distance in _near_pairs(segments, request, lambda: best[0]):
        best[0] = min(best[0], distance(METRIC_TOLERANCE, best[0])[1])
    return best[0]


def clearance_problems(segments, request: PlanRequest) -> list[str]:
    """Every segment that comes closer than the margin to an obstacle (or whose clearance the
    bound cannot prove), as messages naming both."""
    limit = request.margin * (1.0 - 1e-9)
    key = tuple(tuple(tuple(v) for v in vertices) for vertices in request.obstacles)
    problems = [f"obstacles[{j}]: {solid.problem}" for j, solid in
                enumerate(_solids(key, request.dimensions)) if solid.problem]
    if problems:
        return problems
    for i, j, distance in _near_pairs(segments, request, lambda: 2.0 * request.margin + 1e-9):
        # Bounded up to the margin only, and decided at the first point found inside it.
        lower, upper = distance(0.0, limit, True)
        if lower > 0.0 and lower >= limit:
            continue
        problems.append(
            f"segment {i}: collides with obstacles[{j}]" if upper <= 0.0 else
            f"segment {i}: comes within {upper * 1e3:.4f} mm of obstacles[{j}], inside the "
            f"margin of {request.margin * 1e3:.4f} mm" if upper < limit else
            f"segment {i}: clearance from obstacles[{j}] not proven to keep the margin of "
            f"{request.margin * 1e3:.4f} mm (at least {lower * 1e3:.6f} mm)"
        )
    return problems


def _near_pairs(segments, request: PlanRequest, cutoff):
    """(segment index, obstacle index, distance function) of every pair that may be closer than
    `cutoff(best so far)` (m). The function gives (lower, upper) bounds of the pair's distance
    within a tolerance (m): exact in 2D (equal bounds); in 3D certified by branch and bound.

    Every point of an obstacle lies within its spread of its vertices' mean, and every point of
    a segment within half its length of its middle (along the segment), so a pair whose centres
    are further apart than both and the cutoff is skipped; then one whose segment's nearest
    point to the mean is further than the spread and the cutoff."""
    key = tuple(tuple(tuple(v) for v in vertices) for vertices in request.obstacles)
    solids = _solids(key, request.dimensions)
    for i, seg in enumerate(segments):
        middle, half = segment_point(seg, seg.length / 2.0), seg.length / 2.0
        for j, solid in enumerate(solids):
            if solid.problem:
                continue
            if math.dist(middle, solid.mean) - half - solid.spread > cutoff():
                continue  # the segment's ball is further from the obstacle's than the cutoff
            if closest_arc_length(seg, solid.mean)[0] - solid.spread > cutoff():
                continue  # the segment's nearest point to the mean is further than the cutoff
            if request.dimensions == 2:
                d = _segment_polygon_distance(seg, solid.vertices)
                yield i, j, lambda tol, ceiling, decide=False, d=d: (d, d)
            else:
                yield i, j, lambda tol, ceiling, decide=False, seg=seg, solid=solid: \
                    _certified_min(_distance_along(seg, solid), seg.length, tol, ceiling, decide)


def _distance_along(seg, solid):
    """f(s) -> (distance m, |g.t|, |k| |g.n| / 2) at arc length s of the segment, g the unit
    direction from the solid's nearest point (zero inside), t and n the segment's tangent and
    normal there: what _certified_min's bound needs."""
    rotation = quaternion_to_matrix(seg.orientation)
    x_axis, y_axis = tuple(row[0] for row in rotation), tuple(row[1] for row in rotation)
    k = seg.curvature

    def evaluate(s: float) -> tuple[float, float, float]:
        point = segment_point(seg, s)
        distance, direction = solid.nearest(point)
        gx, gy = _dot(direction, x_axis), _dot(direction, y_axis)
        c, n = math.cos(k * s), math.sin(k * s)
        return distance, abs(c * gx + n * gy), abs(k) * abs(c * gy - n * gx) / 2.0

    return evaluate


class _Solid:
    """An obstacle's hull: vertices (2D counter-clockwise, or 3D), their mean and spread, and
    in 3D the facet triangles and half-spaces."""

    def __init__(self, vertices, dimensions: int) -> None:
        points = np.array(sorted({tuple(float(c) for c in v[:dimensions]) for v in vertices}))
        try:
            hull = ConvexHull(points)
        except (QhullError, ValueError):
            hull = None  # too few points, or flat: no facets
        # A 3D obstacle that spans no volume cannot be measured here: the plan is refused.
        self.problem = "its vertices span no volume" if hull is None and dimensions == 3 else ""
        if dimensions == 2:
            self.vertices = ([tuple(float(c) for c in points[i]) for i in hull.vertices]
                             if hull is not None else _extremes(points))
        elif hull is None:
            self.vertices, self.triangles, self.halfspaces = [tuple(points[0])], [], []
        else:
            self.vertices = [tuple(float(c) for c in points[i]) for i in hull.vertices]
            self.triangles = [tuple(tuple(float(c) for c in points[i]) for i in simplex)
                              for simplex in hull.simplices]
            self.halfspaces = [tuple(float(c) for c in plane) for plane in hull.equations]
        three = [(*v, 0.0)[:3] for v in self.vertices]
        self.mean = tuple(sum(p[i] for p in three) / len(three) for i in range(3))
        self.spread = max(math.dist(self.mean, p) for p in three)

    def nearest(self, point) -> tuple[float, tuple[float, float, float]]:
        """3D: (exact distance m from a point, the unit direction from the solid's nearest
        point to it), (0, zero) inside. The nearest point lies on a facet triangle whose plane
        the point is outside of (the normal cone there holds the direction to the point), so
        only those are searched."""
        x, y, z = point
        facing = [triangle for triangle, (a, b, c, d) in zip(self.triangles, self.halfspaces,
                                                             strict=True)
                  if a * x + b * y + c * z + d > 0.0]
        if not facing:
            return 0.0, (0.0, 0.0, 0.0)
        distance, nearest = min((_point_triangle_distance(point, *triangle)
                                 for triangle in facing), key=lambda pair: pair[0])
        if distance == 0.0:
            return 0.0, (0.0, 0.0, 0.0)
        return distance, tuple(c / distance for c in _sub(point, nearest))


@functools.lru_cache(maxsize=8)
def _solids(obstacles, dimensions: int) -> list[_Solid]:
    """The hulls of a request's obstacles, kept for the few latest requests (verifying a plan
    and measuring its clearance both need them)."""
    return [_Solid(vertices, dimensions) for vertices in obstacles]


def _extremes(points) -> list[tuple[float, float]]:
    """A flat 2D point set's hull: its two farthest-apart points (one, when all coincide)."""
    if len(points) == 1:
        return [tuple(map(float, points[0]))]
    pairs = [(math.dist(a, b), tuple(map(float, a)), tuple(map(float, b)))
             for a in points for b in points]
    _, a, b = max(pairs)
    return [a] if a == b else [a, b]


# --- 2D: exact, in complex numbers -------------------------------------------------------------

def _cross(u: complex, v: complex) -> float:
    return u.real * v.imag - u.imag * v.real


def _inside(p: complex, ring: list[complex]) -> bool:
    """p in the counter-clockwise convex polygon `ring` (3 or more vertices), boundary too."""
    return all(_cross(b - a, p - a) >= 0.0 for a, b in zip(ring, ring[1:] + ring[:1],
                                                             strict=True))


def _to_segment(p: complex, a: complex, b: complex) -> float:
    """Distance from p to the segment a-b."""
    ab = b - a
    length2 = ab.real * ab.real + ab.imag * ab.imag
    if length2 == 0.0:
        return abs(p - a)
    t = min(1.0, max(0.0, ((p - a) * ab.conjugate()).real / length2))
    return abs(p - (a + t * ab))


def _segments_meet(a: complex, b: complex, c: complex, d: complex) -> bool:
    """Segments a-b and c-d share a point (touching counts)."""
    d1, d2 = _cross(b - a, c - a), _cross(b - a, d - a)
    d3, d4 = _cross(d - c, a - c), _cross(d - c, b - c)
    if d1 * d2 < 0.0 and d3 * d4 < 0.0:
        return True
    return min(_to_segment(c, a, b), _to_segment(d, a, b), _to_segment(a, c, d),
               _to_segment(b, c, d)) == 0.0


class _Arc:
    """An arc about `centre` of radius r from angle `start` through the signed `sweep` (rad)."""

    def __init__(self, centre: complex, r: float, start: float, sweep: float) -> None:
        self.centre, self.r, self.start, self.sweep = centre, r, start, sweep

    def holds(self, angle: float) -> bool:
        """The direction `angle` (rad) from the centre lies within the arc."""
        turned = (angle - self.start) % math.tau if self.sweep >= 0.0 else \
            (self.start - angle) % math.tau
        return turned <= abs(self.sweep)

    def to_point(self, p: complex, ends: tuple[complex, complex]) -> float:
        """Distance from p to the arc: radial where p's direction lies on it, else to an end."""
        nearest = min(abs(p - ends[0]), abs(p - ends[1]))
        if p != self.centre and self.holds(cmath.phase(p - self.centre)):
            nearest = min(nearest, abs(abs(p - self.centre) - self.r))
        return nearest

    def to_segment(self, a: complex, b: complex, ends: tuple[complex, complex]) -> float:
        """Distance from the arc to the segment a-b (0 where they cross)."""
        ab = b - a
        candidates = [self.to_point(a, ends), self.to_point(b, ends),
                      _to_segment(ends[0], a, b), _to_segment(ends[1], a, b)]
        if ab != 0:
            unit = ab / abs(ab)
            t = ((self.centre - a) * unit.conjugate()).real  # the centre's foot along a-b
            foot = a + t * unit
            h = abs(self.centre - foot)
            if h <= self.r:  # the line meets the circle: does the segment meet the arc?
                half = math.sqrt(self.r * self.r - h * h)
                for s in (t - half, t + half):
                    q = a + s * unit
                    if 0.0 <= s <= abs(ab) and self.holds(cmath.phase(q - self.centre)):
                        return 0.0
            elif 0.0 <= t <= abs(ab) and self.holds(cmath.phase(foot - self.centre)):
                candidates.append(h - self.r)  # the radius toward the line, perpendicular to it
        return min(candidates)


def _segment_polygon_distance(seg, vertices) -> float:
    """Exact distance between a 2D plan segment and the convex polygon of `vertices` (counter-
    clockwise, 1 or more), 0 when they meet."""
    ring = [complex(x, y) for x, y in vertices]
    start = complex(seg.position[0], seg.position[1])
    end_point = segment_point(seg, seg.length)
    end = complex(end_point[0], end_point[1])
    if len(ring) >= 3 and (_inside(start, ring) or _inside(end, ring)):
        return 0.0
    edges = list(zip(ring, ring[1:] + ring[:1], strict=True)) if len(ring) >= 3 else \
        [(ring[0], ring[-1])]
    if seg.curvature == 0.0:
        if any(_segments_meet(start, end, a, b) for a, b in edges):
            return 0.0
        return min(min(_to_segment(a, start, end), _to_segment(b, start, end),
                       _to_segment(start, a, b), _to_segment(end, a, b)) for a, b in edges)
    _, _, z, w = seg.orientation
    heading = cmath.exp(2j * math.atan2(z, w))  # a 2D segment turns about z only
    centre = start + 1j * heading / seg.curvature
    arc = _Arc(centre, abs(1.0 / seg.curvature), cmath.phase(start - centre),
               seg.curvature * seg.length)
    return min(arc.to_segment(a, b, (start, end)) for a, b in edges)


# --- 3D: exact point distances, bounded along a segment ---------------------------------------

def _sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


def _dot(u, v) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _point_triangle_distance(p, a, b, c) -> tuple[float, tuple[float, float, float]]:
    """(distance, closest point) from p to the triangle abc: the closest point by the Voronoi
    region of p (vertex, edge or face; Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = _sub(b, a), _sub(c, a), _sub(p, a)
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return _to(p, a)
    bp = _sub(p, b)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return _to(p, b)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return _to(p, a, d1 / (d1 - d3), ab)
    cp = _sub(p, c)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return _to(p, c)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return _to(p, a, d2 / (d2 - d6), ac)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return _to(p, b, (d4 - d3) / ((d4 - d3) + (d5 - d6)), _sub(c, b))
    scale = 1.0 / (va + vb + vc)
    return _to(p, a, vb * scale, ab, vc * scale, ac)


def _to(p, o, s: float = 0.0, v=(0.0, 0.0, 0.0), r: float = 0.0, w=(0.0, 0.0, 0.0)):
    """(|p - q|, q) for q = o + s v + r w."""
    q = (o[0] + s * v[0] + r * w[0], o[1] + s * v[1] + r * w[1], o[2] + s * v[2] + r * w[2])
    return math.dist(p, q), q


def _certified_min(f, length: float, tol: float, ceiling: float,
                   decide: bool = False) -> tuple[float, float]:
    """(lower, upper) bounds of min(least value of the distance on [0, length], ceiling),
    upper - lower <= tol (m), by branch and bound. f(s) gives (d, a, b) at arc length s: the
    distance there, and the coefficients of its fall within h of arc length, at most
    min(h, a h + b h^2) (_distance_along). Intervals that cannot go below `ceiling` are
    dropped, so a ceiling proves a bound fast; with `decide`, the search ends at the first
    distance found below the ceiling (upper is then that distance, not the least): whether
    the segment keeps the ceiling is decided."""

    def bounded(lo: float, hi: float) -> tuple[float, float]:
        """(the value at the interval's middle, a lower bound on the interval)."""
        value, a, b = f((lo + hi) / 2.0)
        h = (hi - lo) / 2.0
        return value, value - min(h, a * h + b * h * h) - ROUNDING

    best = min(f(0.0)[0], f(length)[0])
    if length <= 0.0:
        return max(0.0, min(best, ceiling)), best
    value, bound = bounded(0.0, length)
    best = min(best, value)
    heap = [(bound, 0.0, length)]
    lower, evaluations = math.inf, 0
    while heap and not (decide and best < ceiling):
        bound, a, b = heapq.heappop(heap)
        if bound >= min(best, ceiling) - tol:
            lower = min(lower, bound)
            break
        m = (a + b) / 2.0
        for lo, hi in ((a, m), (m, b)):
            value, child = bounded(lo, hi)
            evaluations += 1
            best = min(best, value)
            if child < min(best, ceiling) - tol and evaluations < MAX_EVALUATIONS:
                heapq.heappush(heap, (child, lo, hi))
            else:
                lower = min(lower, child)
    lower = min([lower, best] + [bound for bound, _, _ in heap])
    return max(0.0, min(lower, ceiling)), best
