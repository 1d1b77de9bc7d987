"""CAN buses (python-can) and the simulated actuator.

The driver talks to a `can.BusABC` only: `socketcan` on hardware (channel by parameter), any
other python-can interface by name, or `virtual` together with `ActuatorSimulator`, which plays
the actuator on the same virtual channel for tests and the demo.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import can

from needle_driver.protocol import (
    ACTUATOR_HOLDING,
    ACTUATOR_IDLE,
    ACTUATOR_MOVING,
    ACTUATOR_STOPPED,
    MODE_INSERT,
    MODE_SAFE_STOP,
    AliveCounter,
    Protocol,
    ProtocolError,
)
from needle_driver.worker import Worker


class BusError(RuntimeError):
    """A CAN bus that cannot be opened or used; the message names the interface and channel."""


def open_bus(interface: str, channel: str, **options) -> can.BusABC:
    """Open a python-can bus; unknown interfaces and channels are BusErrors, not tracebacks."""
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise BusError(f"interface {interface!r} is not a python-can interface (known: {known})")
    try:
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as error:
        raise BusError(
            f"cannot open CAN interface {interface!r} channel {channel!r}: {error}"
        ) from None


class TappedBus(can.BusABC):
    """Wraps a bus: every frame sent or received also goes to `listeners` (a CAN log), and
    while `refuse` is set every send fails as a broken bus would (fault injection)."""

    def __init__(
        self, bus: can.BusABC, listeners: list | None = None, channel: str = "can"
    ) -> None:
        self.bus = bus
        self.channel = channel
        self.listeners = list(listeners or [])
        self.refuse = False
        self.channel_info = getattr(bus, "channel_info", "tapped")
        super().__init__(channel=None)

    def _tap(self, msg: can.Message) -> None:
        for listener in self.listeners:
            listener(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.refuse:
            raise can.CanOperationError("send refused (injected fault)")
        self.bus.send(msg, timeout)
        msg.timestamp, msg.is_rx, msg.channel = time.time(), False, self.channel
        self._tap(msg)

    def _recv_internal(self, timeout: float | None):
        msg = self.bus.recv(timeout)
        if msg is not None:
            msg.is_rx, msg.channel = True, self.channel
            self._tap(msg)
        return msg, False

    def shutdown(self) -> None:
        for listener in self.listeners:
            if hasattr(listener, "stop"):  # a can.Listener (a log); plain callables need none
                listener.stop()
        super().shutdown()
        self.bus.shutdown()


def open_can_log(path: str) -> can.Listener:
    """A python-can log writer chosen by the file's extension (.log candump, .asc, .blf...)."""
    try:
        return can.Logger(path)
    except (ValueError, OSError) as error:
        raise BusError(f"cannot write the CAN log {path!r}: {error}") from None


@dataclass
class InjectedFaults:
    """Faults the simulator can be told to show (tests and demos only)."""

    drop_status: bool = False  # stop sending status frames
    bad_checksum: bool = False  # corrupt the checksum of every status frame
    stall_counter: bool = False  # repeat the same alive counter
    force_offset: float = 0.0  # N added to the measured force (a slipping tendon)


class ActuatorSimulator(Worker):
    """The actuator on a virtual CAN channel.

    Tendon force follows the command as a first-order lag (time constant `force_tau`, s);
    insertion moves toward the commanded depth at most `max_speed` (m/s); twist follows at most
    `max_twist_rate` (rad/s). Status frames go out every `status_period` (s) from its own thread.
    An emergency stop or a safe-stop command drops the force to zero and stops at once, and so
    does silence: no valid command for `command_timeout` (s) while it holds force or moves.
    """

    def __init__(
        self,
        channel: str,
        protocol: Protocol | None = None,
        force_tau: float = 0.02,
        max_speed: float = 0.01,
        max_twist_rate: float = 2.0,
        status_period: float = 0.005,
        command_timeout: float = 0.1,
    ) -> None:
        self.protocol = protocol or Protocol()
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.force_tau, self.max_speed = force_tau, max_speed
        self.max_twist_rate, self.status_period = max_twist_rate, status_period
        self.command_timeout = command_timeout
        self.last_command_time: float | None = None
        self.faults = InjectedFaults()
        self.force = self.depth = self.twist = 0.0
        self.target_force = self.target_depth = self.target_twist = 0.0
        self.state = ACTUATOR_IDLE
        self.stopped = False
        self.commands_received = 0
        self.bad_commands = 0
        self.counter = AliveCounter()
        super().__init__()

    thread_name = "actuator-sim"

    def stop(self) -> None:
        super().stop()
        self.bus.shutdown()

    def retract(self) -> None:
        """Put the simulated needle back at the entry, as after a manual retraction."""
        self.force = self.target_force = 0.0
        self.depth = self.target_depth = 0.0
        self.twist = self.target_twist = 0.0

    def _handle(self, frame: can.Message) -> None:
        ids = self.protocol.ids
        try:
            if frame.arbitration_id == ids["EmergencyStop"]:
                self.protocol.decode_emergency_stop(frame)
                self._safe_stop()
            elif frame.arbitration_id == ids["NeedleCommand"]:
                command = self.protocol.decode_command(frame)
                self.commands_received += 1
                self.last_command_time = time.perf_counter()
                if command.mode == MODE_SAFE_STOP:
                    self._safe_stop()
                    return
                self.stopped = False
                self.target_force = command.tendon_force
                self.target_twist = command.twist
                self.target_depth = command.insertion_depth if command.mode == MODE_INSERT \
                    else self.depth
        except ProtocolError:
            self.bad_commands += 1

    def _safe_stop(self) -> None:
        self.stopped = True
        self.force = self.target_force = 0.0
        self.target_depth = self.depth
        self.state = ACTUATOR_STOPPED

    def _step(self, dt: float) -> None:
        silent = self.last_command_time is not None and \
            time.perf_counter() - self.last_command_time > self.command_timeout
        if silent and not self.stopped:
            self._safe_stop()
        self.force += (self.target_force - self.force) * (1.0 - math.exp(-dt / self.force_tau))
        step = self.max_speed * dt
        self.depth += max(-step, min(step, self.target_depth - self.depth))
        turn = self.max_twist_rate * dt
        self.twist += max(-turn, min(turn, math.remainder(self.target_twist - self.twist,
                                                          math.tau)))
        if not self.stopped:
            moving = abs(self.target_depth - self.depth) > 1e-7
            self.state = ACTUATOR_MOVING if moving else (
                ACTUATOR_HOLDING if self.commands_received else ACTUATOR_IDLE
            )

    def _run(self) -> None:
        last = time.perf_counter()
        next_status = last
        while self._running.is_set():
            frame = self.bus.recv(timeout=max(0.0, next_status - time.perf_counter()))
            if frame is not None:
                self._handle(frame)
                continue
            now = time.perf_counter()
            self._step(now - last)
            last = now
            next_status += self.status_period
            if now - next_status > self.status_period:
                next_status = now + self.status_period
            self._send_status()

    def _send_status(self) -> None:
        faults = self.faults
        if faults.drop_status:
            return
        counter = self.counter.value if faults.stall_counter else self.counter.next()
        frame = self.protocol.status(
            self.force + faults.force_offset, self.depth, math.remainder(self.twist, math.tau),
            self.state, 0, counter,
        )
        if faults.bad_checksum:
            frame.data[-1] ^= 0x5A
        try:
            self.bus.send(frame)
        except can.CanError:
            pass
