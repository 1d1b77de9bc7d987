"""The simulated actuator, and fault injection for tests, benchmarks and the demo.

`ActuatorSimulator` plays the actuator on a python-can virtual channel: it decodes the driver's
frames with the same DBC and answers with status frames, as the device would. `SendFaults` wraps
a bus whose sends can be made to fail, as a broken bus would.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import can

from needle_driver.codes import ActuatorState, CommandMode
from needle_driver.loop import Worker
from needle_driver.protocol import AliveCounter, Protocol, ProtocolError


class SendFaults(can.BusABC):
    """Wraps a bus: while `refuse` is set, every send fails as a broken bus would; the next
    `refuse_next` sends fail too (a bus that refuses a moment)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.refuse = False
        self.refuse_next = 0
        self.channel_info = getattr(bus, "channel_info", "faulty")
        super().__init__(channel=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.refuse or self.refuse_next > 0:
            self.refuse_next = max(0, self.refuse_next - 1)
            raise can.CanOperationError("send refused (injected fault)")
        self.bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        return self.bus.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.bus.shutdown()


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
        self.state = ActuatorState.IDLE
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
                if command.mode == CommandMode.SAFE_STOP:
                    self._safe_stop()
                    return
                self.stopped = False
                self.target_force = command.tendon_force
                self.target_twist = command.twist
                self.target_depth = command.insertion_depth if command.mode == CommandMode.INSERT \
                    else self.depth
        except ProtocolError:
            self.bad_commands += 1

    def _safe_stop(self) -> None:
        self.stopped = True
        self.force = self.target_force = 0.0
        self.target_depth = self.depth
        self.state = ActuatorState.STOPPED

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
            self.state = ActuatorState.MOVING if moving else (
                ActuatorState.HOLDING if self.commands_received else ActuatorState.IDLE
            )

    def _run(self) -> None:
        last = time.perf_counter()
        next_status = last
        while self._running.is_set():
            frame = self.bus.recv(timeout=max(0.0, next_status - time.perf_counter()))
            if frame is not None:
                self._handle(frame)
            now = time.perf_counter()
            if now < next_status:  # frames keep coming: the status still goes out on time
                continue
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
