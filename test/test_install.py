"""The colcon install tree: entry points installed where `ros2 run` looks, needle_msgs usable."""

import os

import pytest
from conftest import BIN_DIR, VENV

EXECUTABLES = ["planner", "needle-plan", "needle-console", "needle-demo"]


@pytest.mark.parametrize("name", EXECUTABLES)
def test_entry_point_installed(name):
    path = BIN_DIR / name
    assert path.is_file(), f"{path} missing: run scripts/setup"
    assert os.access(path, os.X_OK), f"{path} is not executable"
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith(f"#!{VENV}/bin/python"), f"{name} runs {shebang!r}, not the venv"


def test_needle_msgs_round_trip_through_rclpy_serialization():
    try:
        from needle_msgs.msg import Plan, Segment
    except ImportError as exc:  # pragma: no cover - environment problem, say how to fix it
        pytest.fail(f"needle_msgs does not import ({exc}): run via scripts/test or source "
                    "scripts/env.sh after scripts/setup")
    from rclpy.serialization import deserialize_message, serialize_message

    plan = Plan(plan_id=7, status=Plan.STATUS_OK, reason="", min_radius=0.03, margin=0.001)
    plan.header.frame_id = "world"
    segment = Segment(curvature=-12.5, length=0.0101, twist=0.25)
    segment.start.position.x = 0.01
    segment.start.orientation.w = 1.0
    plan.segments.append(segment)
    plan.metrics.length = 0.0101
    plan.metrics.min_clearance = float("inf")

    data = serialize_message(plan)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, Plan)
    assert back == plan
    assert back.segments[0].curvature == -12.5
    assert back.segments[0].start.position.x == 0.01
    assert (Plan.STATUS_OK, Plan.STATUS_INVALID_INPUT, Plan.STATUS_INFEASIBLE) == (0, 1, 2)
