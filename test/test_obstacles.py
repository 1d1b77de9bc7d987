"""Convex obstacles: hulls, exact distances to points, lines and arcs, and offset corners.

Hypothesis checks the exact distances against dense sampling of each piece (Pose2D.advance),
and the offset corners against points at exactly the margin around the hull; analytic cases
pin down a few values. Obstacles are hulls of 1..7 points in a 20 mm box (SI units, m).
"""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needle_planner.collision.polygon import (
    Polygon,
    convex_hull,
    offset_corners,
    piece_distance,
    point_distance,
    segment_distance,
)
from needle_planner.geometry.frames import TAU, Pose2D

SAMPLES = 2000  # steps of the dense sampling of a piece
EPS = 1e-12  # m

# Coordinates on a 1 nm grid: no 1e-300 m edges whose cross products underflow.
coordinate = st.floats(-0.01, 0.01, allow_nan=False, allow_infinity=False).map(
    lambda x: round(x, 9))
points = st.tuples(coordinate, coordinate)
point_lists = st.lists(points, min_size=1, max_size=7)
obstacles = point_lists.map(lambda ps: Polygon(tuple(convex_hull(ps))))
micrometres = st.integers(-10_000, 10_000).map(lambda i: i * 1e-6)
grid_points = st.tuples(micrometres, micrometres)


@st.composite
def edge_point_obstacles(draw):
    """Hulls of 3 points on a 1 um grid and a point on the segment between the first two (up to
    rounding): the binary hull may keep it as a vertex that turns by almost 0."""
    a, b, c = draw(grid_points), draw(grid_points), draw(grid_points)
    t = draw(st.floats(0.0, 1.0))
    m = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
    return Polygon(tuple(convex_hull([a, b, c, m])))


near = st.floats(-0.02, 0.02, allow_nan=False, allow_infinity=False)
poses = st.builds(Pose2D, near, near, st.floats(-math.pi, math.pi))
arc_curvatures = st.builds(lambda sign, k: sign * k, st.sampled_from([-1.0, 1.0]),
                           st.floats(5.0, 100.0))
margins = st.floats(1e-4, 5e-3)

SQUARE = Polygon(((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)))


def cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def square(cx: float, cy: float, half: float) -> Polygon:
    return Polygon(((cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half),
                     (cx - half, cy + half)))


def sampled(obstacle: Polygon, start: Pose2D, curvature: float, length: float):
    """(least distance of the samples, whether a sample lies inside) over SAMPLES steps."""
    best, inside = math.inf, False
    for i in range(SAMPLES + 1):
        pose = start.advance(curvature, length * i / SAMPLES)
        p = (pose.x, pose.y)
        inside = inside or obstacle.contains(p)
        best = min(best, point_distance(obstacle, p))
    return best, inside


def check_against_samples(obstacle: Polygon, start: Pose2D, curvature: float, length: float):
    exact = piece_distance(obstacle, start, curvature, length)
    best, inside = sampled(obstacle, start, curvature, length)
    context = (obstacle, start, curvature, length, exact, best)
    assert exact >= 0.0, context
    assert exact <= best + EPS, context
    assert best - exact <= length / SAMPLES + EPS, context
    if inside:
        assert exact == 0.0, context


# convex_hull


@given(point_lists)
def test_hull_is_ccw_convex_subset_containing_every_point(pts):
    hull = convex_hull(pts)
    assert 1 <= len(hull) <= len(set(pts))
    assert set(hull) <= set(pts)
    assert len(set(hull)) == len(hull)
    if len(hull) >= 3:
        n = len(hull)
        for i in range(n):
            assert cross(hull[i - 1], hull[i], hull[(i + 1) % n]) > 0.0, hull
        area2 = sum(hull[i - 1][0] * hull[i][1] - hull[i][0] * hull[i - 1][1] for i in range(n))
        assert area2 > 0.0
    obstacle = Polygon(tuple(hull))
    for p in pts:
        assert obstacle.contains(p) or point_distance(obstacle, p) <= EPS, (hull, p)


def test_hull_of_a_square_with_interior_and_edge_points():
    pts = [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0), (0.5, 0.0), (1.0, 0.0), (0.0, 1.0), (0.2, 0.7)]
    assert convex_hull(pts) == [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]


@given(points, st.integers(1, 5))
def test_hull_of_one_point_repeated(p, count):
    assert convex_hull([p] * count) == [p]


@given(points, points)
def test_hull_of_two_points(p, q):
    hull = convex_hull([p, q, p])
    assert hull == sorted({p, q})


@given(st.lists(st.integers(-64, 64), min_size=1, max_size=10),
       st.sampled_from([(1, 0), (0, 1), (1, 3), (-2, 5)]), points)
def test_hull_of_collinear_points_is_its_two_ends(steps, direction, origin):
    # Dyadic coordinates on a line: every cross product is exactly 0.
    unit = 2.0 ** -10
    base = (round(origin[0] / unit) * unit, round(origin[1] / unit) * unit)
    pts = [(base[0] + t * direction[0] * unit, base[1] + t * direction[1] * unit) for t in steps]
    hull = convex_hull(pts)
    expected = sorted(set(pts))
    assert hull == (expected if len(expected) == 1 else [expected[0], expected[-1]])


# point_distance and contains


def test_point_distance_to_the_unit_square():
    assert point_distance(SQUARE, (2.0, 0.5)) == 1.0
    assert point_distance(SQUARE, (2.0, 2.0)) == pytest.approx(math.sqrt(2.0), abs=EPS)
    assert point_distance(SQUARE, (-0.5, 0.25)) == 0.5
    for p in [(0.5, 0.5), (0.0, 0.0), (1.0, 0.5), (0.25, 1.0)]:  # inside and on the boundary
        assert SQUARE.contains(p)
        assert point_distance(SQUARE, p) == 0.0
    assert not SQUARE.contains((1.0 + 1e-9, 0.5))


def test_point_distance_to_degenerate_obstacles():
    dot = Polygon(((0.001, 0.002),))
    assert point_distance(dot, (0.004, 0.006)) == pytest.approx(0.005, abs=EPS)
    stick = Polygon(((0.0, 0.0), (0.01, 0.0)))
    assert point_distance(stick, (0.005, 0.003)) == pytest.approx(0.003, abs=EPS)
    assert point_distance(stick, (0.013, -0.004)) == pytest.approx(0.005, abs=EPS)


@given(obstacles, st.lists(st.floats(0.0, 1.0), min_size=1, max_size=7))
def test_convex_combinations_of_vertices_are_inside(obstacle, weights):
    v = obstacle.vertices
    total = sum(weights[: len(v)])
    if total == 0.0:
        weights, total = [1.0], 1.0
    w = [x / total for x in weights[: len(v)]]
    p = (sum(wi * vi[0] for wi, vi in zip(w, v, strict=False)),
         sum(wi * vi[1] for wi, vi in zip(w, v, strict=False)))
    assert point_distance(obstacle, p) <= EPS


# piece_distance against sampling


@settings(max_examples=60, deadline=None)
@given(obstacles, poses, st.floats(1e-4, 0.04))
def test_line_distance_matches_sampling(obstacle, start, length):
    check_against_samples(obstacle, start, 0.0, length)


@settings(max_examples=100, deadline=None)
@given(obstacles, poses, arc_curvatures, st.floats(1e-3, 1.0))
def test_arc_distance_matches_sampling(obstacle, start, curvature, fraction):
    check_against_samples(obstacle, start, curvature, fraction * TAU / abs(curvature))


@settings(max_examples=40, deadline=None)
@given(obstacles, st.floats(-math.pi, math.pi), arc_curvatures, st.floats(0.05, 1.0),
       st.floats(0.0, 1.0))
def test_arc_starting_on_a_vertex_ring(obstacle, heading, curvature, fraction, ring):
    # Start close to the obstacle (up to 2 mm off its first vertex), so many arcs cross it.
    vx, vy = obstacle.vertices[0]
    start = Pose2D(vx + 0.002 * ring * math.cos(heading + 1.0),
                   vy + 0.002 * ring * math.sin(heading + 1.0), heading)
    check_against_samples(obstacle, start, curvature, fraction * TAU / abs(curvature))


@settings(max_examples=80, deadline=None)
@given(obstacles, st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
       st.floats(-math.pi, math.pi), st.one_of(st.just(0.0), arc_curvatures),
       st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_piece_aimed_through_the_obstacle(obstacle, weights, heading, curvature, before, after):
    # The piece passes through a point of the hull (a convex combination of its vertices) with
    # the given heading, `before` and `after` its share of the reach (a circle, or 30 mm) from
    # there: its ends may lie inside, on either side or both outside.
    v = obstacle.vertices
    w = [x + 1e-3 for x in weights[: len(v)]]
    total = sum(w)
    target = Pose2D(sum(wi * p[0] for wi, p in zip(w, v, strict=False)) / total,
                    sum(wi * p[1] for wi, p in zip(w, v, strict=False)) / total, heading)
    reach = 0.03 if curvature == 0.0 else TAU / abs(curvature) / 2
    start = target.advance(curvature, -before * reach)
    length = (before + after) * reach
    if length > 0.0:
        check_against_samples(obstacle, start, curvature, length)
    if len(v) >= 3 and not obstacle.contains((start.x, start.y)):
        # The target is inside: the piece meets the hull (up to the rounding of the backing off).
        assert piece_distance(obstacle, start, curvature, length) <= EPS


# piece_distance: analytic arcs

QUARTER = (Pose2D(0.01, 0.0, math.pi / 2), 100.0, 0.01 * math.pi / 2)  # radius 10 mm, (0, 0)
QUARTER_CW = (Pose2D(0.0, 0.01, 0.0), -100.0, 0.01 * math.pi / 2)  # the same arc, clockwise


@pytest.mark.parametrize("arc", [QUARTER, QUARTER_CW])
def test_quarter_circle_to_a_square_beyond_its_start(arc):
    obstacle = Polygon(((0.02, -0.005), (0.03, -0.005), (0.03, 0.005), (0.02, 0.005)))
    assert piece_distance(obstacle, *arc) == pytest.approx(0.01, abs=EPS)


@pytest.mark.parametrize("arc", [QUARTER, QUARTER_CW])
def test_quarter_circle_around_a_small_square_at_its_centre(arc):
    # The arc keeps radius 10 mm from the centre; the square's corner (2, 2) mm lies on the
    # arc's middle radius, so the distance is 10 mm - 2 sqrt(2) mm (not the 8 mm at the ends).
    obstacle = square(0.0, 0.0, 0.002)
    assert piece_distance(obstacle, *arc) == pytest.approx(0.01 - 0.002 * math.sqrt(2), abs=EPS)


@pytest.mark.parametrize("arc", [QUARTER, QUARTER_CW])
def test_quarter_circle_away_from_the_square_side(arc):
    # Square [-7, -3] mm squared, behind the arc: the nearest pair is an end of the arc and the
    # square's corner (-3, -3) mm, whose bearing (225 degrees) is off the arc.
    obstacle = square(-0.005, -0.005, 0.002)
    expected = math.hypot(0.01 + 0.003, 0.003)  # from (10, 0) mm to the corner (-3, -3) mm
    assert piece_distance(obstacle, *arc) == pytest.approx(expected, abs=EPS)


@pytest.mark.parametrize("arc", [QUARTER, QUARTER_CW])
def test_quarter_circle_through_a_square(arc):
    c = 0.01 / math.sqrt(2)
    assert piece_distance(square(c, c, 0.001), *arc) == 0.0  # both ends outside
    assert piece_distance(square(0.0105, 0.0, 0.001), *arc) == 0.0  # start inside
    assert piece_distance(square(0.0, 0.0105, 0.001), *arc) == 0.0  # end inside


def test_full_circle_around_a_square():
    start = Pose2D(0.01, 0.0, math.pi / 2)
    assert piece_distance(square(0.0, 0.0, 0.002), start, 100.0, TAU / 100.0) == pytest.approx(
        0.01 - 0.002 * math.sqrt(2), abs=EPS)
    # Clockwise, outside the circle: from (10, 0) mm to the square's edge x = 15 mm.
    clockwise = Pose2D(0.01, 0.0, -math.pi / 2)
    assert piece_distance(square(0.016, 0.0, 0.001), clockwise, -100.0, TAU / 100.0) == (
        pytest.approx(0.005, abs=EPS))


def test_arc_tangent_to_an_edge_from_outside():
    # The circle of radius 10 mm around (0, 0) passes 1 mm short of the edge x = 11 mm.
    obstacle = Polygon(((0.011, -0.003), (0.015, -0.003), (0.015, 0.003), (0.011, 0.003)))
    start = Pose2D(0.0, -0.01, 0.0)  # heading +x at the bottom: through (10, 0) mm
    assert piece_distance(obstacle, start, 100.0, 0.01 * math.pi) == pytest.approx(0.001, abs=EPS)
    # Only the first eighth of a turn: the end (7.07, -7.07) mm is closest to the corner.
    eighth = 0.01 * math.pi / 4
    end = start.advance(100.0, eighth)
    expected = math.hypot(0.011 - end.x, -0.003 - end.y)
    assert piece_distance(obstacle, start, 100.0, eighth) == pytest.approx(expected, abs=EPS)


# segment_distance


@pytest.mark.parametrize("a, b", [
    ((0.5, -1.0), (0.5, 0.0)),  # ends on the bottom edge
    ((-1.0, 0.0), (2.0, 0.0)),  # along the bottom edge
    ((-1.0, 1.0), (1.0, -1.0)),  # through the corner (0, 0) only
    ((-1.0, 0.5), (2.0, 0.5)),  # straight through
    ((1.0, -1.0), (1.0, 0.5)),  # along the right edge, ending on it
    ((0.25, 0.25), (0.75, 0.5)),  # inside
])
def test_segment_meeting_the_square_has_distance_zero(a, b):
    assert segment_distance(SQUARE, a, b) == 0.0
    assert segment_distance(SQUARE, b, a) == 0.0


@pytest.mark.parametrize("d", [0.25, 1e-3, 0.0625])
def test_segment_parallel_to_an_edge(d):
    for a, b in [((-1.0, -d), (2.0, -d)),  # below the bottom edge, overlapping it
                 ((0.25, 1.0 + d), (0.75, 1.0 + d)),  # above the top edge, within it
                 ((1.0 + d, -3.0), (1.0 + d, 3.0))]:  # right of the right edge
        assert segment_distance(SQUARE, a, b) == pytest.approx(d, abs=EPS)
        assert segment_distance(SQUARE, b, a) == pytest.approx(d, abs=EPS)
    # Beyond the edge's end, the distance is from the corner.
    assert segment_distance(SQUARE, (2.0, -d), (3.0, -d)) == pytest.approx(math.hypot(1.0, d))


def test_segment_along_a_diagonal_through_the_square_has_distance_zero():
    # From (-5, -2) mm to (10, 4) mm through the rectangle's corners (0, 0) and (5, 2) mm: the
    # segment crosses the interior (its midpoint (2.5, 1) mm is inside) but meets no edge
    # strictly, so it must come out 0, not the rounding residue of a point-segment distance.
    rectangle = Polygon(((0.0, 0.0), (0.005, 0.0), (0.005, 0.002), (0.0, 0.002)))
    a, b = (-0.005, -0.002), (0.01, 0.004)
    assert rectangle.contains((0.0025, 0.001))
    assert segment_distance(rectangle, a, b) == 0.0
    assert segment_distance(rectangle, b, a) == 0.0


@given(obstacles, points, points)
def test_segment_distance_is_symmetric(obstacle, a, b):
    assert segment_distance(obstacle, a, b) == pytest.approx(
        segment_distance(obstacle, b, a), abs=EPS)


# offset_corners


def offset_samples(obstacle: Polygon, margin: float, directions: int = 64):
    """Points at exactly `margin` from the hull: around each vertex, and off each edge on both
    sides (the inner side is inside the offset too)."""
    out = []
    for vx, vy in obstacle.vertices:
        for j in range(directions):
            a = TAU * j / directions
            out.append((vx + margin * math.cos(a), vy + margin * math.sin(a)))
    for (ax, ay), (bx, by) in obstacle.edges:
        length = math.hypot(bx - ax, by - ay)
        if length == 0.0:
            continue
        nx, ny = (by - ay) / length, -(bx - ax) / length
        for t in (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0):
            px, py = ax + t * (bx - ax), ay + t * (by - ay)
            out.append((px + margin * nx, py + margin * ny))
            out.append((px - margin * nx, py - margin * ny))
    return out


@settings(max_examples=200, deadline=None)
@given(st.one_of(obstacles, edge_point_obstacles()), margins)
def test_offset_corners_keep_the_margin_and_enclose_the_offset(obstacle, margin):
    corners = offset_corners(obstacle, margin)
    for c in corners:
        d = point_distance(obstacle, c)
        assert d >= margin - EPS, (obstacle, margin, c, d)
        assert d <= margin / math.cos(math.pi / 8) + EPS, (obstacle, margin, c, d)
    enclosure = Polygon(tuple(convex_hull(corners)))
    for q in offset_samples(obstacle, margin):
        assert point_distance(enclosure, q) <= 1e-9, (obstacle, margin, q)


def test_offset_corners_of_a_point_and_a_square():
    margin = 0.001
    reach = margin / math.cos(math.pi / 8)
    corners = offset_corners(Polygon(((0.0, 0.0),)), margin)
    assert len(corners) == 8
    assert all(math.hypot(*c) == pytest.approx(reach, abs=EPS) for c in corners)
    # A square turns 90 degrees at each corner: two corners each, at the 22.5 degree tangents.
    corners = offset_corners(square(0.0, 0.0, 0.005), margin)
    assert len(corners) >= 8
    for c in corners:
        assert point_distance(square(0.0, 0.0, 0.005), c) == pytest.approx(reach, abs=EPS)


def test_offset_corners_at_a_vertex_on_a_straight_edge():
    # (16, 9) mm lies on the edge from (10, 0) to (30, 30) mm in decimal, but its binary value
    # lies a hair outside, so the hull keeps it as a vertex turning left by ~1e-16 rad. The
    # corners there must still keep the margin: none may lie inside the obstacle.
    obstacle = Polygon(tuple(convex_hull([(0.01, 0.0), (0.03, 0.0), (0.03, 0.03),
                                           (0.016, 0.009)])))
    assert len(obstacle.vertices) == 4
    margin = 0.001
    for c in offset_corners(obstacle, margin):
        assert point_distance(obstacle, c) >= margin - EPS, c
