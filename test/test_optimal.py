"""mode: optimal: never worse than the look-ahead, every plan verified, loops removed where a
loop-free plan exists, and refused where it is not available."""

import math
from dataclasses import replace

from hypothesis import given, settings
from hypothesis import strategies as st

from needle_planner.cost import CostWeights, pieces_cost
from needle_planner.force_model import default_calibration_path, load_calibration
from needle_planner.plan import STATUS_INVALID_INPUT, PlanRequest
from needle_planner.planner import curvature_bounds, plan_request
from needle_planner.verify import verify_plan

MODEL = load_calibration(default_calibration_path())


def cost(plan) -> float:
    return pieces_cost([(s.curvature, s.length) for s in plan.segments], MODEL, CostWeights())


def chain(steps):
    x, y, heading, points = 0.0, 0.0, 0.0, []
    for distance, turn in steps:
        heading += turn
        x, y = x + distance * math.cos(heading), y + distance * math.sin(heading)
        points.append((x, y, 0.0))
    return tuple(points)


@given(st.lists(st.tuples(st.floats(0.004, 0.03), st.floats(-0.9, 0.9)), min_size=1,
                max_size=6),
       st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(-0.004, 0.004)), max_size=2))
@settings(max_examples=40, deadline=None)
def test_optimal_is_verified_and_never_worse_than_the_look_ahead(steps, placements):
    points = chain(steps)
    path = [(0.0, 0.0, 0.0), *points]
    obstacles = []
    for fraction, offset in placements:
        a, b = path[0], path[1]
        cx, cy = a[0] + fraction * (b[0] - a[0]), a[1] + fraction * (b[1] - a[1]) + offset
        square = ((cx - 0.001, cy - 0.001, 0.0), (cx + 0.001, cy - 0.001, 0.0),
                  (cx + 0.001, cy + 0.001, 0.0), (cx - 0.001, cy + 0.001, 0.0))
        if all(math.hypot(p[0] - cx, p[1] - cy) > 0.004 for p in path):
            obstacles.append(square)
    request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), points, 0.03, margin=0.0005,
                          obstacles=tuple(obstacles))
    greedy = plan_request(request, MODEL)
    optimal = plan_request(replace(request, mode="optimal"), MODEL)
    assert optimal.status == greedy.status
    if not greedy.ok:
        return
    assert verify_plan(optimal.segments, request, curvature_bounds(request, MODEL)) == []
    assert cost(optimal) <= cost(greedy) * (1 + 1e-12)


def test_optimal_removes_the_look_aheads_loop_on_a_smooth_chain():
    # A smooth chain (bench_planner's smooth family) where one greedy exit leaves a later
    # waypoint inside the turning circle: the look-ahead loops, 1.47 m for 0.12 m of chord;
    # choosing the headings together does not.
    points = tuple((x, y, 0.0) for x, y in (
        (0.015916, 0.00201), (0.02762, 0.006344), (0.035412, 0.01116), (0.041601, 0.016276),
        (0.048649, 0.02337), (0.062477, 0.036375), (0.077884, 0.04733), (0.085254, 0.052311),
        (0.09568, 0.06025), (0.102026, 0.066544)))
    request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), points, 0.03)
    greedy = plan_request(request, MODEL)
    optimal = plan_request(replace(request, mode="optimal"), MODEL)
    assert greedy.ok and optimal.ok
    assert any(abs(s.curvature * s.length) > math.pi for s in greedy.segments)
    assert optimal.metrics.length < 0.2 < greedy.metrics.length
    assert cost(optimal) < cost(greedy)
    assert verify_plan(optimal.segments, request, curvature_bounds(request, MODEL)) == []
    assert not any(abs(s.curvature * s.length) > math.pi for s in optimal.segments)


def test_optimal_in_3d_is_refused_naming_the_mode():
    request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), ((0.03, 0.0, 0.01),), 0.03,
                          dimensions=3, mode="optimal")
    plan = plan_request(request, MODEL)
    assert plan.status == STATUS_INVALID_INPUT and plan.reason.startswith("mode:")
