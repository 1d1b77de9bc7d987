"""What RViz and Foxglove get of a plan (ros.views): the path serialized in bulk reads back, in
rclpy's own deserialization, as the poses sample_plan gives, each with the request's header."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from needle_planner.geometry.frames import yaw_quaternion
from needle_planner.geometry.segments import sample_plan, sample_segment
from needle_planner.io.scenario import load_scenario
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import load_calibration
from needle_planner.model.plan import Plan, Segment
from needle_planner.ros.views import MOST_POSES, path_cdr
from needle_planner.search.planner import plan_request

MODEL = load_calibration(default_calibration_path())
SCENARIOS = default_calibration_path().parent / "scenarios"
PLANS = {name: plan_request(load_scenario(SCENARIOS / f"{name}.yaml").request, MODEL)
         for name in ("gentle", "twisting_3d")}


def straight_plan(length: float, pieces: int) -> Plan:
    return Plan("ok", "", tuple(
        Segment((i * length / pieces, 0.0, 0.0), yaw_quaternion(0.0), 0.0, length / pieces)
        for i in range(pieces)))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(name=st.sampled_from(sorted(PLANS)), frame_id=st.text(max_size=12),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1),
       step=st.floats(0.0002, 0.01))
def test_the_path_reads_back_as_the_plans_samples(name, frame_id, sec, nanosec, step):
    plan = PLANS[name]
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = sec, nanosec
    path = deserialize_message(path_cdr(plan, header, step), Path)
    expected = np.concatenate([np.hstack([p, q]) for p, q in
                               sample_plan(plan.segments, step, MOST_POSES)])
    got = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z,
                     s.pose.orientation.x, s.pose.orientation.y, s.pose.orientation.z,
                     s.pose.orientation.w] for s in path.poses])
    assert path.header.frame_id == frame_id and (got == expected).all()
    assert {(s.header.frame_id, s.header.stamp.sec, s.header.stamp.nanosec)
            for s in path.poses} == {(frame_id, sec, nanosec)}


def test_the_samples_are_the_segment_formulas():
    """sample_plan, in bulk, gives what sample_segment gives one segment at a time."""
    for plan in PLANS.values():
        for segment, (positions, orientations) in zip(
                plan.segments, sample_plan(plan.segments, 0.0005, MOST_POSES), strict=True):
            reference = sample_segment(segment, 0.0005)
            assert np.allclose(positions, [p for p, _ in reference], rtol=0, atol=1e-15)
            assert np.allclose(orientations, [q for _, q in reference], rtol=0, atol=1e-15)


@pytest.mark.parametrize("length, pieces", [(1.0, 1), (1.0, 1000), (0.001, 3)])
def test_a_long_plans_path_stays_bounded(length, pieces):
    path = deserialize_message(path_cdr(straight_plan(length, pieces), Header(), 0.0005), Path)
    assert len(path.poses) <= MOST_POSES + 2 * pieces
    assert path.poses[-1].pose.position.x == pytest.approx(length)
    assert all(math.isfinite(s.pose.position.x) for s in path.poses)


def test_a_plan_without_segments_has_an_empty_path():
    empty = Plan("invalid_input", "waypoints: the list is empty", ())
    assert deserialize_message(path_cdr(empty, Header(frame_id="world"), 0.0005), Path).poses == []
