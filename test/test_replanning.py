"""The planner's session rules without DDS: what gets planned from the entry, what continues the
executing plan and from which depth, when a driver status is too old, and when obstacles
replan."""

from dataclasses import replace

import pytest

from needle_planner.io.scenario import load_scenario
from needle_planner.model.config_files import default_calibration_path, scenarios_dir
from needle_planner.model.driver_state import DriverState
from needle_planner.model.force_model import load_calibration
from needle_planner.model.limits import RequestLimits
from needle_planner.model.plan import STATUS_INFEASIBLE, STATUS_INVALID_INPUT, InputError
from needle_planner.replanning import RECENT_PLANS, PlannerSettings, ReplanningSession
from needle_planner.search.planner import plan_request

MODEL = load_calibration(default_calibration_path())
REQUEST = load_scenario(scenarios_dir() / "gentle.yaml").request
SETTINGS = PlannerSettings(replan_lead=0.002, driver_status_timeout=1.0)


def moved_last(request, dy=0.002):
    *kept, (x, y, z) = request.waypoints
    return replace(request, waypoints=(*kept, (x, y + dy, z)))


def test_a_request_with_no_driver_heard_is_planned_from_the_entry():
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    assert (first.plan_id, first.continues, first.plan.ok) == (1, 0, True)
    assert first.plan.splice_depth == 0.0


@pytest.mark.parametrize("state, lead", [(DriverState.EXECUTING, 0.002),
                                         (DriverState.PAUSED, 0.0), (DriverState.DONE, 0.0)])
def test_an_inserted_driver_gets_a_continuation_from_its_depth(state, lead):
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    session.driver_status(state, first.plan_id, 0.03, now=10.0)
    second = session.plan(moved_last(REQUEST), 10.5, SETTINGS)
    assert second.plan.ok, second.plan.reason
    assert second.continues == first.plan_id
    assert second.plan.splice_depth == pytest.approx(0.03 + lead)


def test_a_take_over_never_lies_beyond_the_executing_plans_end():
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    length = first.plan.metrics.length
    session.driver_status(DriverState.EXECUTING, first.plan_id, length - 0.0005, now=0.0)
    take_over = session.take_over(0.1, SETTINGS)
    assert take_over.depth == length and take_over.plan is first.plan


@pytest.mark.parametrize("case", ["stale idle", "idle", "at the entry", "unknown plan",
                                  "forgotten plan"])
def test_otherwise_a_new_plan_starts_at_the_entry(case):
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    plan_id, state, depth, now = first.plan_id, DriverState.EXECUTING, 0.03, 10.5
    if case == "stale idle":
        state, now = DriverState.IDLE, 11.01  # older than driver_status_timeout
    elif case == "idle":
        state = DriverState.IDLE
    elif case == "at the entry":
        depth = 0.0
    elif case == "unknown plan":
        plan_id = 99
    else:
        for _ in range(RECENT_PLANS):
            session.plan(REQUEST, 0.0, SETTINGS)
    session.driver_status(state, plan_id, depth, now=10.0)
    assert session.take_over(now, SETTINGS) is None
    assert session.plan(REQUEST, now, SETTINGS).continues == 0


@pytest.mark.parametrize("state", [DriverState.EXECUTING, DriverState.PAUSED, DriverState.DONE])
def test_with_the_needle_in_and_the_driver_out_of_reach_a_request_is_infeasible(state):
    """The driver last said it had this planner's plan inserted, more than
    driver_status_timeout ago (a link lost): a plan from the entry would be refused by the
    driver (a FAULT, the needle in), a continuation needs where it is. The request is answered
    infeasible, saying why and what to do; heard again, the same request is continued."""
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    session.driver_status(state, first.plan_id, 0.03, now=10.0)
    answer = session.plan(moved_last(REQUEST), 11.01, SETTINGS)
    assert answer.plan.status == STATUS_INFEASIBLE and answer.continues == 0
    assert answer.plan.reason.startswith(
        "the planner does not hear the driver: its latest driver_status, 1.0 s ago "
        "(driver_status_timeout 1 s), had plan 1 inserted 30.00 mm"), answer.plan.reason
    assert "send the request again once the driver is heard" in answer.plan.reason
    assert answer.plan_id not in session.published
    # The same obstacles sent again are the request sent again (they changed nothing else).
    assert session.receive_obstacles(session.obstacles)
    assert session.plan(InputError("points: empty"), 11.02, SETTINGS).plan.status == \
        STATUS_INVALID_INPUT  # bad input still says what is wrong with it
    session.driver_status(state, first.plan_id, 0.03, now=12.0)
    again = session.plan(moved_last(REQUEST), 12.1, SETTINGS)
    assert again.plan.ok and again.continues == first.plan_id, again.plan.reason
    assert not session.receive_obstacles(session.obstacles)


def test_a_continuation_that_cannot_be_made_is_named_and_continues_nothing():
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, SETTINGS)
    session.driver_status(DriverState.EXECUTING, first.plan_id, 0.05, now=0.0)
    *rest, = REQUEST.waypoints
    moved = replace(REQUEST, waypoints=((rest[0][0], rest[0][1] + 0.002, 0.0), *rest[1:]))
    answer = session.plan(moved, 0.1, SETTINGS)
    assert answer.plan.status == STATUS_INVALID_INPUT and answer.continues == 0
    assert answer.plan.reason.startswith("waypoints[0]: moved")


def test_obstacles_replan_only_when_they_change_and_a_request_was_made():
    session = ReplanningSession(MODEL)
    box = (((0.03, 0.02, 0.0), (0.032, 0.02, 0.0), (0.031, 0.022, 0.0)),)
    assert not session.receive_obstacles(box)  # no request yet
    session.plan(REQUEST, 0.0, SETTINGS)
    assert not session.receive_obstacles(box)  # the same obstacles
    assert session.receive_obstacles(())
    assert not session.receive_obstacles(())


def test_bad_input_a_bad_calibration_and_a_defect_are_answered_not_raised(monkeypatch):
    session = ReplanningSession(MODEL)
    bad = session.plan(InputError("entry.orientation: not a unit quaternion"), 0.0, SETTINGS)
    assert (bad.plan_id, bad.plan.status) == (1, STATUS_INVALID_INPUT)
    assert bad.plan.reason == "entry.orientation: not a unit quaternion"
    none = ReplanningSession(None, "calibration: cal.yaml: missing key 'a'")
    assert none.plan(REQUEST, 0.0, SETTINGS).plan.reason == "calibration: cal.yaml: missing key 'a'"

    def defect(*args):
        raise ZeroDivisionError("a planner defect")

    monkeypatch.setattr("needle_planner.replanning.plan_request", defect)
    answer = session.plan(REQUEST, 0.0, SETTINGS)
    assert answer.plan_id == 2 and answer.plan.reason.startswith("internal planner error")
    assert "ZeroDivisionError: a planner defect" in answer.defect


def test_the_settings_mode_and_weights_are_what_is_planned_with(monkeypatch):
    seen = []

    def planned(request, model, weights, budget, limits):
        seen.append((request.mode, weights, budget, limits))
        return plan_request(request, model, weights, budget, limits)

    monkeypatch.setattr("needle_planner.replanning.plan_request", planned)
    settings = replace(SETTINGS, mode="optimal", insertion_force=0.7, twist_cost=0.05,
                       anytime_budget_2d=0.04, replan_budget=0.01)
    limits = RequestLimits(max_waypoints=7)
    session = ReplanningSession(MODEL)
    first = session.plan(REQUEST, 0.0, settings, limits)
    ((mode, weights, budget, used),) = seen
    assert mode == "optimal" and budget == 0.04 and used == limits
    assert (weights.insertion_force, weights.curvature_change, weights.twist) == (
        0.7, settings.curvature_change_cost, 0.05)
    # During an insertion the search is cut to replan_budget.
    session.driver_status(DriverState.EXECUTING, first.plan_id, 0.02, now=0.0)
    assert settings.budget(2, during_insertion=True) == 0.01
    assert session.plan(moved_last(REQUEST), 0.1, settings).continues == first.plan_id
