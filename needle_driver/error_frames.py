"""CAN error frames as Linux SocketCAN reports them (linux/can/error.h), decoded into bus events.

A SocketCAN error frame carries its error classes as bits of the CAN ID (python-can: a frame
with `is_error_frame` set and the classes in `arbitration_id`) and details in its 8 data bytes:
data[1] the controller's problem (warning, passive, active again), data[2]-[3] where a protocol
violation happened, data[6]/data[7] the transmit/receive error counters (valid with
CAN_ERR_CNT, and in a controller-state report). `decode_error_frame` reads one into a
`BusEvent`; `error_frame` builds one as the kernel would (the simulated actuator injects these).
The bus states are the kernel's `enum can_state` (error-active, warning, passive, bus-off).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

import can

from needle_driver.protocol import ProtocolError


class ErrorClass(IntFlag):
    """The error classes of the CAN ID (CAN_ERR_*)."""

    TX_TIMEOUT = 0x001  # CAN_ERR_TX_TIMEOUT: a frame not sent in time
    LOST_ARBITRATION = 0x002  # CAN_ERR_LOSTARB
    CONTROLLER = 0x004  # CAN_ERR_CRTL: controller problem, data[1]
    PROTOCOL = 0x008  # CAN_ERR_PROT: protocol violation, data[2] and data[3]
    TRANSCEIVER = 0x010  # CAN_ERR_TRX: transceiver status, data[4]
    NO_ACK = 0x020  # CAN_ERR_ACK: no other node acknowledged a frame sent
    BUS_OFF = 0x040  # CAN_ERR_BUSOFF
    BUS_ERROR = 0x080  # CAN_ERR_BUSERROR
    RESTARTED = 0x100  # CAN_ERR_RESTARTED: the controller restarted (after bus-off)
    COUNTERS = 0x200  # CAN_ERR_CNT: data[6] and data[7] hold the error counters


class ControllerProblem(IntFlag):
    """data[1] of a CAN_ERR_CRTL frame (CAN_ERR_CRTL_*)."""

    RX_OVERFLOW = 0x01
    TX_OVERFLOW = 0x02
    RX_WARNING = 0x04  # receive error counter reached the warning level (96)
    TX_WARNING = 0x08
    RX_PASSIVE = 0x10  # receive error counter reached the error-passive level (128)
    TX_PASSIVE = 0x20
    ACTIVE = 0x40  # back to error-active


class BusState(IntEnum):
    """The CAN controller's state (the kernel's enum can_state)."""

    ERROR_ACTIVE = 0
    ERROR_WARNING = 1
    ERROR_PASSIVE = 2
    BUS_OFF = 3


PROTOCOL_LOCATION_ACK = 0x19  # CAN_ERR_PROT_LOC_ACK, data[3]: in the ACK slot
ERROR_FRAME_LENGTH = 8  # CAN_ERR_DLC
WARNING_LEVEL, PASSIVE_LEVEL = 96, 128  # error counter levels of the warning and passive states

_KNOWN_CLASSES = 0x3FF
_STATE_OF_PROBLEM = (
    (ControllerProblem.RX_PASSIVE | ControllerProblem.TX_PASSIVE, BusState.ERROR_PASSIVE),
    (ControllerProblem.RX_WARNING | ControllerProblem.TX_WARNING, BusState.ERROR_WARNING),
    (ControllerProblem.ACTIVE, BusState.ERROR_ACTIVE),
)
_CLASS_NAMES = {
    ErrorClass.TX_TIMEOUT: "transmit timeout", ErrorClass.LOST_ARBITRATION: "arbitration lost",
    ErrorClass.PROTOCOL: "protocol violation", ErrorClass.TRANSCEIVER: "transceiver problem",
    ErrorClass.NO_ACK: "no ACK", ErrorClass.BUS_OFF: "bus-off",
    ErrorClass.BUS_ERROR: "bus error", ErrorClass.RESTARTED: "controller restarted",
}
_PROBLEM_NAMES = {
    ControllerProblem.RX_OVERFLOW: "RX overflow", ControllerProblem.TX_OVERFLOW: "TX overflow",
    ControllerProblem.RX_WARNING: "RX warning", ControllerProblem.TX_WARNING: "TX warning",
    ControllerProblem.RX_PASSIVE: "RX passive", ControllerProblem.TX_PASSIVE: "TX passive",
    ControllerProblem.ACTIVE: "error-active again",
}


@dataclass(frozen=True)
class BusEvent:
    """One error frame, decoded: its classes, the controller's problem, the bus state it
    reports (or its counters mean; None: neither), the error counters (None: not in it)."""

    classes: ErrorClass
    controller: ControllerProblem
    state: BusState | None
    tx_errors: int | None
    rx_errors: int | None

    def state_after(self, previous: BusState) -> BusState:
        """The controller's state after this event, from `previous`."""
        return previous if self.state is None else self.state

    def describe(self) -> str:
        """What happened, in a few words: 'bus-off', 'controller TX passive (tx errors 128,
        rx errors 0)'."""
        parts = [name for flag, name in _CLASS_NAMES.items() if flag in self.classes]
        if self.controller:
            parts.append("controller " + ", ".join(
                name for flag, name in _PROBLEM_NAMES.items() if flag in self.controller))
        elif ErrorClass.CONTROLLER in self.classes:
            parts.append("controller problem (unspecified)")
        text = "; ".join(parts) or "error frame without a class"
        if self.tx_errors is not None:
            text += f" (tx errors {self.tx_errors}, rx errors {self.rx_errors})"
        return text


def decode_error_frame(frame: can.Message) -> BusEvent:
    """The bus event of a SocketCAN error frame; ProtocolError naming what does not fit (not an
    error frame, unknown class bits, not 8 data bytes)."""
    if not frame.is_error_frame:
        raise ProtocolError(f"frame 0x{frame.arbitration_id:x} is not an error frame")
    classes = frame.arbitration_id
    if classes & ~_KNOWN_CLASSES:
        raise ProtocolError(f"error frame: class bits 0x{classes & ~_KNOWN_CLASSES:x} are no "
                            "SocketCAN error class")
    data = bytes(frame.data)
    if len(data) != ERROR_FRAME_LENGTH:
        raise ProtocolError(f"error frame: {len(data)} data bytes, expected "
                            f"{ERROR_FRAME_LENGTH}")
    classes = ErrorClass(classes)
    controller = ControllerProblem(data[1] & 0x7F) if ErrorClass.CONTROLLER in classes \
        else ControllerProblem(0)
    if ErrorClass.BUS_OFF in classes:
        state = BusState.BUS_OFF
    elif ErrorClass.RESTARTED in classes:
        state = BusState.ERROR_ACTIVE
    else:
        state = next((s for problems, s in _STATE_OF_PROBLEM if controller & problems), None)
    counted = ErrorClass.COUNTERS in classes or ErrorClass.CONTROLLER in classes
    tx_errors, rx_errors = (data[6], data[7]) if counted else (None, None)
    if ErrorClass.RESTARTED in classes and not counted:
        tx_errors, rx_errors = 0, 0  # a restart clears the counters (ISO 11898-1)
    if state is None and tx_errors is not None:
        state = state_of_counters(tx_errors, rx_errors)
    return BusEvent(classes, controller, state, tx_errors, rx_errors)


def state_of_counters(tx_errors: int, rx_errors: int) -> BusState:
    """The state error counters mean: passive from 128 (ISO 11898-1), warning from 96."""
    worst = max(tx_errors, rx_errors)
    if worst >= PASSIVE_LEVEL:
        return BusState.ERROR_PASSIVE
    return BusState.ERROR_WARNING if worst >= WARNING_LEVEL else BusState.ERROR_ACTIVE


def error_frame(classes: ErrorClass, controller: int = 0,
                tx_errors: int | None = None, rx_errors: int = 0,
                protocol_location: int = 0) -> can.Message:
    """An error frame as the kernel sends it; with `tx_errors` the counters and CAN_ERR_CNT."""
    data = bytearray(ERROR_FRAME_LENGTH)
    data[1] = int(controller)
    data[3] = protocol_location
    if tx_errors is not None:
        classes |= ErrorClass.COUNTERS
        data[6], data[7] = tx_errors, rx_errors
    return can.Message(arbitration_id=int(classes), data=data, is_error_frame=True,
                       is_extended_id=False)
