"""The colcon install tree: every entry point installed where `ros2 run` looks and starting,
needle_msgs usable."""

import os
import re
import subprocess

import pytest
from conftest import BIN_DIR, REPO_ROOT, SESSION_DOMAIN_ID, VENV, overlay_env

# setup.py's console_scripts: name = module:function
ENTRY_POINTS = dict(re.findall(r'"([\w-]+) = ([\w.]+):main"', (REPO_ROOT / "setup.py").read_text()))
NODES = {"planner", "driver", "foxglove_bridge"}  # started by the process tests


def test_setup_names_every_executable():
    assert set(ENTRY_POINTS) == NODES | {"needle-plan", "needle-console", "needle-demo",
                                        "needle-calibrate", "needle-record", "needle-replay",
                                        "needle-report", "needle-actuator-sim",
                                        "needle-tissue-sim"}


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_entry_point_installed(name):
    path = BIN_DIR / name
    assert path.is_file(), f"{path} missing: run scripts/setup"
    assert os.access(path, os.X_OK), f"{path} is not executable"
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith(f"#!{VENV}/bin/python"), f"{name} runs {shebang!r}, not the venv"


@pytest.mark.integration
@pytest.mark.parametrize("name", sorted(set(ENTRY_POINTS) - NODES))
def test_every_tool_starts_and_answers_help(name):
    result = subprocess.run([str(BIN_DIR / name), "--help"], env=overlay_env(SESSION_DOMAIN_ID),
                            stdin=subprocess.DEVNULL, capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith("usage: ") and name in result.stdout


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


def test_one_version_everywhere():
    # Every plan carries needle_planner.__version__: the package metadata must say the same.
    from needle_planner import __version__

    assert re.search(r'version="([^"]+)"', (REPO_ROOT / "setup.py").read_text())[1] == __version__
    assert re.search(r"<version>([^<]+)</version>",
                     (REPO_ROOT / "package.xml").read_text())[1] == __version__
