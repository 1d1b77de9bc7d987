"""SocketCAN error frames decoded into bus events (needle_driver.error_frames), against the values
of linux/can/error.h and python-can's SocketCAN frame layout; no ROS."""

import can
import pytest
from can.interfaces.socketcan import constants
from can.interfaces.socketcan.socketcan import build_can_frame, dissect_can_frame
from hypothesis import given, settings
from hypothesis import strategies as st

from needle_driver.error_frames import (
    BusState,
    ControllerProblem,
    ErrorClass,
    decode_error_frame,
    error_frame,
    state_of_counters,
)
from needle_driver.protocol import ProtocolError
from needle_driver.simulator import BusFault, bus_fault_frame


def test_the_classes_and_states_are_the_kernels():
    """linux/can/error.h and linux/can/netlink.h (enum can_state), copied here by hand."""
    assert {c.name: c.value for c in ErrorClass} == {
        "TX_TIMEOUT": 0x001, "LOST_ARBITRATION": 0x002, "CONTROLLER": 0x004,
        "PROTOCOL": 0x008, "TRANSCEIVER": 0x010, "NO_ACK": 0x020, "BUS_OFF": 0x040,
        "BUS_ERROR": 0x080, "RESTARTED": 0x100, "COUNTERS": 0x200}
    assert {p.name: p.value for p in ControllerProblem} == {
        "RX_OVERFLOW": 0x01, "TX_OVERFLOW": 0x02, "RX_WARNING": 0x04, "TX_WARNING": 0x08,
        "RX_PASSIVE": 0x10, "TX_PASSIVE": 0x20, "ACTIVE": 0x40}
    assert [s.value for s in BusState] == [0, 1, 2, 3]


def raw(classes: int, data: bytes) -> can.Message:
    """An error frame as python-can's socketcan interface hands it over."""
    return can.Message(arbitration_id=classes, data=data, is_error_frame=True,
                       is_extended_id=False)


@pytest.mark.parametrize("classes, data1, state", [
    (0x004, 0x04, BusState.ERROR_WARNING),  # CRTL, RX warning
    (0x004, 0x08, BusState.ERROR_WARNING),  # CRTL, TX warning
    (0x004, 0x10, BusState.ERROR_PASSIVE),  # CRTL, RX passive
    (0x004, 0x20, BusState.ERROR_PASSIVE),  # CRTL, TX passive
    (0x004, 0x28, BusState.ERROR_PASSIVE),  # TX warning and passive: the worse
    (0x004, 0x40, BusState.ERROR_ACTIVE),  # CRTL, active again
    (0x040, 0x00, BusState.BUS_OFF),
    (0x044, 0x20, BusState.BUS_OFF),  # bus-off with a passive report: bus-off
    (0x100, 0x00, BusState.ERROR_ACTIVE),  # restarted
])
def test_controller_reports_set_the_bus_state(classes, data1, state):
    event = decode_error_frame(raw(classes, bytes([0, data1, 0, 0, 0, 0, 0, 0])))
    assert event.state == state
    assert event.state_after(BusState.ERROR_PASSIVE) == state


def test_the_counters_come_from_bytes_6_and_7_when_the_frame_has_them():
    counted = decode_error_frame(raw(0x208, bytes([0, 0, 0, 0x19, 0, 0, 100, 7])))
    assert (counted.tx_errors, counted.rx_errors) == (100, 7)
    assert counted.state == BusState.ERROR_WARNING  # what 100 means, the frame saying nothing
    state_report = decode_error_frame(raw(0x004, bytes([0, 0x10, 0, 0, 0, 0, 3, 130])))
    assert (state_report.tx_errors, state_report.rx_errors) == (3, 130)
    plain = decode_error_frame(raw(0x002, bytes([5, 0, 0, 0, 0, 0, 200, 200])))
    assert (plain.tx_errors, plain.rx_errors, plain.state) == (None, None, None)
    assert plain.state_after(BusState.ERROR_WARNING) == BusState.ERROR_WARNING
    restarted = decode_error_frame(raw(0x100, bytes(8)))
    assert (restarted.tx_errors, restarted.rx_errors) == (0, 0)


@pytest.mark.parametrize("counts, state", [
    ((0, 0), BusState.ERROR_ACTIVE), ((95, 0), BusState.ERROR_ACTIVE),
    ((96, 0), BusState.ERROR_WARNING), ((0, 127), BusState.ERROR_WARNING),
    ((128, 0), BusState.ERROR_PASSIVE), ((0, 255), BusState.ERROR_PASSIVE)])
def test_the_state_error_counters_mean(counts, state):
    assert state_of_counters(*counts) == state


@pytest.mark.parametrize("fault, state, words", [
    (BusFault.WARNING, BusState.ERROR_WARNING, "controller TX warning (tx errors 96"),
    (BusFault.PASSIVE, BusState.ERROR_PASSIVE, "controller TX passive (tx errors 128"),
    (BusFault.BUS_OFF, BusState.BUS_OFF, "bus-off"),
    (BusFault.RESTART, BusState.ERROR_ACTIVE, "controller restarted"),
    (BusFault.NO_ACK, BusState.ERROR_PASSIVE, "no ACK"),
])
def test_the_simulators_bus_faults_decode_as_what_they_say(fault, state, words):
    event = decode_error_frame(bus_fault_frame(fault))
    assert event.state == state and words in event.describe()


def test_a_built_error_frame_is_the_kernels_layout():
    """python-can's socketcan frame of it: CAN_ERR_FLAG with the classes, 8 data bytes."""
    frame = error_frame(ErrorClass.CONTROLLER, ControllerProblem.TX_PASSIVE, tx_errors=130,
                        rx_errors=4)
    can_id, length, _, data = dissect_can_frame(build_can_frame(frame))
    assert can_id == constants.CAN_ERR_FLAG | 0x004 | 0x200
    assert length == 8 and data == bytes([0, 0x20, 0, 0, 0, 0, 130, 4])


@pytest.mark.parametrize("frame, named", [
    (can.Message(arbitration_id=0x040, data=bytes(8)), "not an error frame"),
    (raw(0x20000004, bytes(8)), "class bits 0x20000000"),
    (raw(0x400, bytes(8)), "class bits 0x400"),
    (raw(0x040, bytes(5)), "5 data bytes, expected 8"),
])
def test_frames_that_are_no_socketcan_error_frame_are_named_errors(frame, named):
    with pytest.raises(ProtocolError, match=named):
        decode_error_frame(frame)


@settings(max_examples=80, deadline=None, derandomize=True)
@given(classes=st.integers(0, 0x3FF), data=st.binary(min_size=8, max_size=8))
def test_every_error_frame_of_known_classes_decodes(classes, data):
    event = decode_error_frame(raw(classes, data))
    assert event.classes == classes
    if classes & 0x040:
        assert event.state == BusState.BUS_OFF
    assert (event.tx_errors is None) == (not classes & 0x204 and not classes & 0x100)
    assert event.describe()
