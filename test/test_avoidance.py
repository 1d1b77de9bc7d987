"""Routing around obstacles: A* and Yen against brute force, margins kept, bad input named."""

import math
from dataclasses import replace

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from needle_planner.collision.checker import PlanarChecker
from needle_planner.collision.polygon import Polygon, convex_hull, point_distance, segment_distance
from needle_planner.geometry.segments import sample_segment
from needle_planner.io.scenario import load_scenario
from needle_planner.model.bounds import curvature_bounds
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import load_calibration
from needle_planner.model.objective import CostWeights, Objective
from needle_planner.model.plan import STATUS_INFEASIBLE, STATUS_INVALID_INPUT, PlanRequest
from needle_planner.search.planner import plan_request
from needle_planner.search.roadmap import VisibilityGraph, _route_cost
from needle_planner.verify import verify_plan

MODEL = load_calibration(default_calibration_path())
OBJECTIVE = Objective(MODEL)
OBSTACLES = load_scenario(default_calibration_path().parent / "scenarios" / "obstacles.yaml")

box = st.tuples(st.floats(0.0, 0.04), st.floats(-0.01, 0.01))


def square(cx, cy, half):
    return Polygon(tuple(convex_hull([(cx - half, cy - half), (cx + half, cy - half),
                                       (cx + half, cy + half), (cx - half, cy + half)])))


def brute_force_costs(graph: VisibilityGraph) -> list[float]:
    """Every loopless route from node 0 to node 1 over the graph's edges, cost sorted."""
    costs, nodes = [], graph.nodes

    def walk(path):
        if path[-1] == 1:
            costs.append(_route_cost([nodes[i] for i in path], OBJECTIVE))
            return
        for v in range(len(nodes)):
            if v not in path and graph.edge(path[-1], v):
                walk(path + [v])

    walk([0])
    return sorted(costs)


@given(st.lists(st.tuples(box, st.floats(0.001, 0.004)), min_size=1, max_size=3))
@settings(max_examples=40, deadline=None)
def test_a_star_and_yen_match_brute_force_on_small_graphs(squares):
    field = PlanarChecker([square(x, y, h) for (x, y), h in squares], margin=0.0005)
    start, goal = (-0.01, 0.0), (0.05, 0.001)
    assume(field.free(start) and field.free(goal))
    graph = VisibilityGraph(field, start, goal)
    graph.nodes = graph.nodes[:7]  # start, goal and five corners: brute force stays small
    expected = brute_force_costs(graph)
    found = [_route_cost(route, OBJECTIVE) for route in graph.routes(OBJECTIVE, 4)]
    if not expected:
        assert found == []
        return
    assert found == pytest.approx(expected[: len(found)], rel=1e-12)
    assert len(found) == min(4, len(expected))


@given(st.lists(st.tuples(box, st.floats(0.001, 0.004)), min_size=1, max_size=2))
@settings(max_examples=40, deadline=None)
def test_tangent_edges_keep_the_shortest_route(squares):
    # The graph keeps only lines tangent to the offset polygons at their corners: the shortest
    # route by length is the same as over every visible pair of nodes.
    field = PlanarChecker([square(x, y, h) for (x, y), h in squares], margin=0.0005)
    start, goal = (-0.01, 0.0), (0.05, 0.001)
    assume(field.free(start) and field.free(goal))
    graph = VisibilityGraph(field, start, goal)
    length_only = Objective(MODEL, CostWeights(curvature_change=0.0))
    # Dijkstra over every visible pair, O(n^2), as plain as it gets.
    nodes = graph.nodes
    distance = [math.inf] * len(nodes)
    distance[0], done = 0.0, set()
    while len(done) < len(nodes):
        u = min((i for i in range(len(nodes)) if i not in done), key=distance.__getitem__)
        done.add(u)
        for v in range(len(nodes)):
            if v not in done and field.visible(nodes[u], nodes[v]):
                distance[v] = min(distance[v], distance[u] + math.dist(nodes[u], nodes[v]))
    found = [_route_cost(route, length_only) for route in graph.routes(length_only, 1)]
    expected = [] if distance[1] == math.inf else [length_only.line_cost(distance[1])]
    assert found == pytest.approx(expected, rel=1e-12)


def test_an_obstacle_beside_the_straight_start_is_passed_with_an_s_bend():
    # Straight ahead passes 0.82 mm from the obstacle's top corner, inside the 1 mm margin, and
    # a 30 mm radius cannot dip under it: the tip must bend left, then right to the waypoint.
    triangle = ((0.00588, -0.00082, 0.0), (0.00673, -0.00288, 0.0), (0.00668, -0.00153, 0.0))
    request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), ((0.0162, -0.00184, 0.0),), 0.03,
                          margin=0.001, obstacles=(triangle,))
    plan = plan_request(request, MODEL)
    assert plan.ok, plan.reason
    assert verify_plan(plan.segments, request, curvature_bounds(request, MODEL)) == []
    assert plan.metrics.min_clearance >= request.margin
    turns = [s.curvature for s in plan.segments if s.curvature]
    assert turns[0] > 0.0 and turns[-1] < 0.0


def test_the_bundled_obstacle_scenario_has_chords_across_obstacles_and_rounds_them():
    request = OBSTACLES.request
    points = [request.entry_position[:2]] + [w[:2] for w in request.waypoints]
    hulls = [Polygon(tuple(convex_hull([v[:2] for v in o]))) for o in request.obstacles]
    blocked = [
        any(segment_distance(h, a, b) < request.margin for h in hulls)
        for a, b in zip(points, points[1:], strict=False)
    ]
    assert sum(blocked) >= 2
    plan = plan_request(request, MODEL)
    assert plan.ok, plan.reason
    assert plan.metrics.min_clearance >= request.margin
    assert verify_plan(plan.segments, request, curvature_bounds(request, MODEL)) == []


def sampled_clearance(plan, hulls):
    points = [p for s in plan.segments for p, _ in sample_segment(s, 0.0002)]
    return min(point_distance(h, p[:2]) for h in hulls for p in points)


smooth_steps = st.lists(st.tuples(st.floats(0.012, 0.025), st.floats(-0.4, 0.4)),
                        min_size=2, max_size=5)


@given(smooth_steps, st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(-0.006, 0.006),
                                        st.floats(0.0008, 0.002)), min_size=1, max_size=5))
@settings(max_examples=60, deadline=None)
def test_every_planned_path_keeps_the_margin(steps, placements):
    x, y, heading, points = 0.0, 0.0, 0.0, []
    for distance, turn in steps:
        heading += turn
        x, y = x + distance * math.cos(heading), y + distance * math.sin(heading)
        points.append((x, y, 0.0))
    # Obstacles near the straight chords, but clear of every waypoint and the entry.
    chain = [(0.0, 0.0)] + [p[:2] for p in points]
    obstacles = []
    for i, (fraction, offset, half) in enumerate(placements):
        a, b = chain[i % (len(chain) - 1)], chain[i % (len(chain) - 1) + 1]
        cx, cy = a[0] + fraction * (b[0] - a[0]), a[1] + fraction * (b[1] - a[1]) + offset
        hull = square(cx, cy, half)
        if all(point_distance(hull, p) > 0.004 for p in chain):
            obstacles.append(tuple((vx, vy, 0.0) for vx, vy in hull.vertices))
    assume(obstacles)
    request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), 0.03, margin=0.0005,
                          obstacles=tuple(obstacles))
    plan = plan_request(request, MODEL)
    if not plan.ok:  # no leg clear of the obstacles; or a plan that loops past the longest
        assert plan.status == STATUS_INFEASIBLE
        assert plan.reason.startswith(("waypoints[", "the plan found is")), plan.reason
        return
    assert verify_plan(plan.segments, request, curvature_bounds(request, MODEL)) == []
    hulls = [Polygon(tuple(convex_hull([v[:2] for v in o]))) for o in obstacles]
    assert plan.metrics.min_clearance >= request.margin
    assert sampled_clearance(plan, hulls) >= request.margin * (1 - 1e-9)


BASE = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), ((0.03, 0.0, 0.0), (0.06, 0.002, 0.0)),
                   0.03, margin=0.001)


@pytest.mark.parametrize(
    "vertices, named",
    [
        (((0.055, 0.0, 0.0), (0.065, 0.0, 0.0), (0.06, 0.006, 0.0)), "waypoints[1] lies inside"),
        (((0.0607, 0.002, 0.0), (0.07, 0.0, 0.0), (0.07, 0.004, 0.0)), "waypoints[1] lies 0.7"),
        (((-0.004, -0.003, 0.0), (0.004, -0.003, 0.0), (0.0, 0.004, 0.0)), "entry.position"),
    ],
)
def test_a_waypoint_or_entry_within_an_obstacle_is_invalid_naming_both(vertices, named):
    plan = plan_request(replace(BASE, obstacles=(vertices,)), MODEL)
    assert plan.status == STATUS_INVALID_INPUT
    assert named in plan.reason and "obstacles[0]" in plan.reason


def test_an_enclosed_waypoint_is_infeasible_naming_the_leg():
    # Four walls around the second waypoint, with gaps narrower than twice the margin.
    cx, cy = 0.06, 0.002
    walls = [
        ((cx - 0.006, cy - 0.006), (cx + 0.0055, cy - 0.005)),
        ((cx + 0.005, cy - 0.006), (cx + 0.006, cy + 0.0055)),
        ((cx - 0.0055, cy + 0.005), (cx + 0.006, cy + 0.006)),
        ((cx - 0.006, cy - 0.0055), (cx - 0.005, cy + 0.006)),
    ]
    obstacles = tuple(
        ((x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)) for (x0, y0), (x1, y1) in walls
    )
    plan = plan_request(replace(BASE, obstacles=obstacles), MODEL)
    assert plan.status == STATUS_INFEASIBLE
    assert plan.reason.startswith("waypoints[1]: no collision-free leg")


def test_a_non_convex_vertex_set_is_taken_as_its_hull_and_the_plan_says_so():
    vertices = ((0.014, 0.004, 0.0), (0.018, 0.004, 0.0), (0.016, 0.008, 0.0), (0.016, 0.005, 0.0))
    plan = plan_request(replace(BASE, obstacles=(vertices,)), MODEL)
    assert plan.ok
    assert "obstacles[0]: taken as the convex hull" in plan.reason


def test_without_obstacles_nothing_changes():
    plain = plan_request(BASE, MODEL)
    far = ((0.2, 0.2, 0.0), (0.21, 0.2, 0.0), (0.2, 0.21, 0.0))
    assert plan_request(replace(BASE, obstacles=(far,)), MODEL).segments == plain.segments
