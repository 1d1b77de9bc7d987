"""The verifier accepts planned plans and rejects every kind of tampering."""

import math
from dataclasses import replace

import pytest

from needle_planner.geometry.frames import yaw_quaternion
from needle_planner.io.scenario import load_scenario
from needle_planner.model.bounds import curvature_bounds
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import load_calibration
from needle_planner.search.planner import plan_request
from needle_planner.verify import verify_plan

MODEL = load_calibration(default_calibration_path())
SCENARIO = load_scenario(default_calibration_path().parent / "scenarios" / "both_ways.yaml")
REQUEST = SCENARIO.request
BOUNDS = curvature_bounds(REQUEST, MODEL)
PLAN = plan_request(REQUEST, MODEL)


def problems(segments, request=REQUEST):
    return verify_plan(tuple(segments), request, BOUNDS)


def tamper(index, **changes):
    segments = list(PLAN.segments)
    segments[index] = replace(segments[index], **changes)
    return segments


def test_a_planned_plan_passes():
    assert PLAN.ok
    assert problems(PLAN.segments) == []


@pytest.mark.parametrize(
    "segments, expected",
    [
        (tamper(2, length=PLAN.segments[2].length * 1.001), "joint 3: position gap"),
        (tamper(3, curvature=PLAN.segments[3].curvature + 1e-3), "joint 4: position gap"),
        (tamper(1, orientation=yaw_quaternion(0.3)), "joint 1: orientation"),
        (tamper(0, position=(0.0, 1e-6, 0.0)), "does not start at the entry position"),
        (tamper(0, length=-0.001), "segment 0: length"),
        (tamper(4, curvature=math.nan), "segment 4: non-finite"),
        (tamper(2, curvature=40.0), "exceeds 1/min_radius"),
        (tamper(1, twist=0.1), "twist in a 2D plan"),
        (tamper(5, position=(*PLAN.segments[5].position[:2], 0.001)), "leaves the xy plane"),
        (PLAN.segments[:-1], "does not end at the last waypoint"),
        ([], "no segments"),
    ],
)
def test_tampered_plans_are_rejected(segments, expected):
    found = problems(segments)
    assert any(expected in p for p in found), found


def test_waypoints_out_of_order_are_rejected():
    reordered = replace(REQUEST, waypoints=(REQUEST.waypoints[1], REQUEST.waypoints[0],
                                            *REQUEST.waypoints[2:]))
    assert any("waypoint 1 is not passed" in p for p in problems(PLAN.segments, reordered))


def test_a_missed_waypoint_is_rejected():
    moved = list(REQUEST.waypoints)
    moved[1] = (moved[1][0], moved[1][1] + 1e-5, 0.0)
    found = problems(PLAN.segments, replace(REQUEST, waypoints=tuple(moved)))
    assert any("waypoint 1 is not passed" in p for p in found), found


def test_curvature_outside_the_calibrated_range_is_rejected():
    narrow = replace(BOUNDS, arc_max=20.0)
    found = verify_plan(PLAN.segments, REQUEST, narrow)
    assert any("outside the calibrated range" in p for p in found), found
