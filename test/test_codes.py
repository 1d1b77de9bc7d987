"""The code's enums against the message constants and the CAN database: one meaning each."""

import cantools
import pytest
from needle_msgs.msg import DriverStatus, TendonCommand
from needle_msgs.msg import Plan as PlanMsg

from needle_driver.codes import ActuatorFault, ActuatorState, CommandMode, Fault, StopReason
from needle_planner.model.config_files import default_dbc_path
from needle_planner.model.driver_state import DriverState
from needle_planner.model.plan import STATUS_INFEASIBLE, STATUS_INVALID_INPUT, STATUS_OK
from needle_planner.ros.convert import STATUS_TO_MSG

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
