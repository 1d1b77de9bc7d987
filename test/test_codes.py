"""The code's enums against the message constants and the CAN database: one meaning each; and
the plan message's wire layout as the driver reads it."""

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from needle_msgs.msg import DriverStatus, TendonCommand
from needle_msgs.msg import Plan as PlanMsg
from needle_msgs.msg import Segment as SegmentMsg
from rclpy.serialization import serialize_message

from needle_driver.codes import ActuatorFault, ActuatorState, CommandMode, Fault, StopReason
from needle_planner.model.config_files import default_dbc_path
from needle_planner.model.driver_state import DriverState
from needle_planner.model.plan import (
    STATUS_INFEASIBLE,
    STATUS_INVALID_INPUT,
    STATUS_OK,
    InputError,
)
from needle_planner.ros.convert import STATUS_TO_MSG, plan_msg_prefix

DBC = cantools.database.load_file(str(default_dbc_path()))


def constants(message, prefix: str) -> dict[str, int]:
    return {name[len(prefix):]: getattr(message, name) for name in dir(message)
            if name.startswith(prefix) and name.isupper()}


@pytest.mark.parametrize("enum, message, prefix", [
    (DriverState, DriverStatus, "STATE_"),
    (Fault, DriverStatus, "FAULT_"),
    (CommandMode, TendonCommand, "MODE_"),
])
def test_enums_are_the_message_constants(enum, message, prefix):
    assert {member.name: member.value for member in enum} == constants(message, prefix)


def test_plan_statuses_are_the_message_constants():
    assert STATUS_TO_MSG == {STATUS_OK: PlanMsg.STATUS_OK,
                             STATUS_INVALID_INPUT: PlanMsg.STATUS_INVALID_INPUT,
                             STATUS_INFEASIBLE: PlanMsg.STATUS_INFEASIBLE}
    assert set(constants(PlanMsg, "STATUS_").values()) == set(STATUS_TO_MSG.values())


@pytest.mark.parametrize("enum, frame, signal", [
    (CommandMode, "NeedleCommand", "Mode"),
    (ActuatorState, "ActuatorStatus", "State"),
    (ActuatorFault, "ActuatorStatus", "FaultCode"),
    (StopReason, "EmergencyStop", "StopReason"),
    (DriverState, "DriverHeartbeat", "DriverState"),
])
def test_enums_are_the_dbc_value_tables(enum, frame, signal):
    choices = DBC.get_message_by_name(frame).get_signal_by_name(signal).choices
    assert {int(value): str(name) for value, name in choices.items()} == {
        member.value: member.name.lower() for member in enum}


@settings(max_examples=60, deadline=None, derandomize=True)
@given(frame_id=st.text(max_size=20), reason=st.text(max_size=40),
       plan_id=st.integers(0, 2**32 - 1), segments=st.integers(0, 40))
def test_a_plan_messages_id_and_size_are_read_from_its_bytes(frame_id, reason, plan_id,
                                                             segments):
    """The driver reads a plan's id and segment count from its CDR bytes before building it:
    the same as rclpy's own serialization says, whatever the strings before them hold."""
    msg = PlanMsg(plan_id=plan_id, reason=reason, segments=[SegmentMsg()] * segments)
    msg.header.frame_id = frame_id
    assert plan_msg_prefix(serialize_message(msg)) == (plan_id, segments)


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00", b"\x07\x01\x00\x00" + bytes(20),
                                 b"\x00\x01\x00\x00" + bytes(7),
                                 b"\x00\x01\x00\x00" + bytes(8) + b"\xff\xff\xff\x7f"])
def test_bytes_that_are_no_plan_message_are_an_input_error(raw):
    with pytest.raises(InputError, match="plan message"):
        plan_msg_prefix(raw)
