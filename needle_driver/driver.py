"""Plan -> command stream, and the safety state machine that sends it (no ROS).

States: IDLE -> ARMED (a plan passed its own re-verification and the force model's range check)
-> EXECUTING -> DONE, with PAUSED in between and `stop` back to IDLE. Any fault -> FAULT: one
zero-force safe-stop command, insertion stopped, the reason kept until `stop` acknowledges it.

The stream: insertion advances at `insertion_speed`; inside segment i the tendon force is
F(k_i) (its sign picks the side) and the twist is the sum of the twists so far. Where force or
twist must change, insertion holds while they ramp at their rate limits, so every depth inside a
segment is driven with that segment's force. Every frame is checked (finite, |force| <= the
model's max force) before it reaches the bus.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from needle_driver.protocol import (
    ACTUATOR_FAULT,
    MODE_HOLD,
    MODE_IDLE,
    MODE_INSERT,
    MODE_SAFE_STOP,
    STOP_FAULT,
    STOP_OPERATOR,
    AliveCounter,
    Command,
    Protocol,
    ProtocolError,
    Status,
)
from needle_driver.worker import Worker
from needle_planner.model.bounds import curvature_bounds
from needle_planner.model.force_model import CurvatureOutOfRange, ForceModel
from needle_planner.model.plan import Plan, PlanRequest
from needle_planner.verify import POSITION_TOLERANCE, verify_plan

IDLE, ARMED, EXECUTING, PAUSED, DONE, FAULT = range(6)
STATE_NAMES = ("IDLE", "ARMED", "EXECUTING", "PAUSED", "DONE", "FAULT")

FAULT_NONE = 0
FAULT_PLAN = 1
FAULT_STATUS_TIMEOUT = 2
FAULT_BAD_FRAMES = 3
FAULT_SEND = 4
FAULT_BUS = 5
FAULT_FORCE_TRACKING = 6
FAULT_EMERGENCY_STOP = 7
FAULT_ACTUATOR = 8
FAULT_INSERTION = 9
FAULT_SETUP = 10


class PlanRefused(ValueError):
    """A plan the driver will not execute; the message says why."""


@dataclass(frozen=True)
class DriverConfig:
    """Execution and safety settings (SI units)."""

    command_rate_hz: float = 100.0
    insertion_speed: float = 0.002  # m/s
    max_force_rate: float = 20.0  # N/s
    max_twist_rate: float = 1.0  # rad/s
    status_timeout: float = 0.1  # s without a valid status frame
    bad_frame_limit: int = 3  # consecutive bad-checksum or stale-counter frames
    force_tolerance: float = 1.0  # N between command and measurement ...
    force_tolerance_time: float = 0.25  # ... for longer than this (s)
    heartbeat_hz: float = 10.0
    max_depth_lead: float = 0.0005  # m the command may run ahead of the measured depth
    depth_tolerance: float = 0.0001  # m between the needle and the plan's end for DONE
    depth_stall_time: float = 1.0  # s the needle may stay too far behind

    def __post_init__(self) -> None:
        for name in ("command_rate_hz", "insertion_speed", "max_force_rate", "max_twist_rate",
                     "status_timeout", "force_tolerance", "force_tolerance_time", "heartbeat_hz",
                     "max_depth_lead", "depth_tolerance", "depth_stall_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")
        if not (isinstance(self.bad_frame_limit, int) and self.bad_frame_limit >= 1):
            raise ValueError(
                f"bad_frame_limit: must be an integer >= 1, got {self.bad_frame_limit}"
            )


@dataclass(frozen=True)
class SegmentDrive:
    """What one segment needs: where it ends (m of insertion), force (N, signed), twist (rad)."""

    start_depth: float
    end_depth: float
    force: float
    twist: float


def drive_profile(plan: Plan, model: ForceModel) -> list[SegmentDrive]:
    """Each segment's depth span, signed tendon force F(k) and absolute twist."""
    drives, depth, twist = [], 0.0, 0.0
    for segment in plan.segments:
        twist += segment.twist
        force = math.copysign(model.tendon_force(segment.curvature), segment.curvature)
        drives.append(SegmentDrive(depth, depth + segment.length, force if segment.curvature else
                                   0.0, math.remainder(twist, math.tau)))
        depth += segment.length
    return drives


def _check_same_prefix(old: list[SegmentDrive], new: list[SegmentDrive], splice: float) -> None:
    """PlanRefused unless the profiles drive the same force and twist at every depth up to
    `splice` (m), with the same segments (so a stream's segment index means the same in both);
    the segment the splice falls in may end there in the new one."""
    for i, drive in enumerate(old):
        if drive.start_depth >= splice - POSITION_TOLERANCE:
            return  # past the splice (at once for a splice at the entry: nothing to repeat)
        other = new[i] if i < len(new) else None
        end = min(drive.end_depth, splice)
        if other is None or abs(other.start_depth - drive.start_depth) > POSITION_TOLERANCE \
                or other.end_depth < end - POSITION_TOLERANCE \
                or not math.isclose(other.force, drive.force, rel_tol=1e-9, abs_tol=1e-9) \
                or abs(math.remainder(other.twist - drive.twist, math.tau)) > 1e-9:
            raise PlanRefused(
                f"it does not repeat the executing plan up to its splice depth "
                f"{splice * 1e3:.3f} mm (segment {i} differs)")
        if drive.end_depth >= splice - POSITION_TOLERANCE:
            return


@dataclass
class CommandStream:
    """The time-parametrised command stream of a profile; `step(dt)` advances it."""

    profile: list[SegmentDrive]
    config: DriverConfig
    depth: float = 0.0
    force: float = 0.0
    twist: float = 0.0
    index: int = 0
    driven: int = 0  # the segment whose force and twist the latest step commanded

    @property
    def done(self) -> bool:
        last = self.profile[-1]
        return self.index == len(self.profile) - 1 and self.depth >= last.end_depth \
            and self.force == last.force and self.twist == last.twist

    def step(self, dt: float) -> None:
        drive = self.profile[self.index]
        self.driven = self.index
        if self.force != drive.force or self.twist != drive.twist:
            # Hold insertion while the tendon force and the twist reach this segment's values.
            df = self.config.max_force_rate * dt
            self.force = drive.force if abs(drive.force - self.force) <= df else \
                self.force + math.copysign(df, drive.force - self.force)
            # Twists are angles in [-pi, pi]: turn the short way (a plan's twist is at most a
            # quarter turn), never back through the long way round where the angle wraps.
            dt_twist = self.config.max_twist_rate * dt
            turn = math.remainder(drive.twist - self.twist, math.tau)
            self.twist = drive.twist if abs(turn) <= dt_twist else \
                math.remainder(self.twist + math.copysign(dt_twist, turn), math.tau)
            return
        self.depth = min(self.depth + self.config.insertion_speed * dt, drive.end_depth)
        if self.depth >= drive.end_depth and self.index + 1 < len(self.profile):
            self.index += 1


@dataclass
class DriverStatusSnapshot:
    state: int = IDLE
    plan_id: int = 0
    segment_index: int = 0
    progress: float = 0.0
    commanded_depth: float = 0.0
    commanded_force: float = 0.0
    measured: Status | None = None
    fault_code: int = FAULT_NONE
    fault: str = ""
    frames_sent: int = 0
    max_abs_force: float = 0.0
    segments_done: int = 0


@dataclass
class _Health:
    last_status_time: float | None = None
    last_counter: int | None = None
    bad_in_row: int = 0
    off_force_since: float | None = None
    behind_since: float | None = None


class Driver:
    """The safety state machine over a CAN bus. Thread-safe: `tick()` runs in the command loop,
    the other methods come from service callbacks."""

    def __init__(
        self,
        bus: can.BusABC,
        model: ForceModel,
        config: DriverConfig | None = None,
        protocol: Protocol | None = None,
        on_command: Callable[[Command, int, int], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus, self.model = bus, model
        self.config = config or DriverConfig()
        self.protocol = protocol or Protocol()
        self.on_command = on_command
        self.clock = clock
        self.lock = threading.RLock()
        self.counter = AliveCounter()
        self.status = DriverStatusSnapshot()
        self.stream: CommandStream | None = None
        self.total_length = 0.0
        self.health = _Health()
        self.max_depth = self.protocol.signal_range("NeedleCommand", "InsertionDepth")[1]
        self._last_heartbeat = -math.inf

    # --- commands from the operator -------------------------------------------------------
    def load_plan(self, plan: Plan, request: PlanRequest, plan_id: int = 0,
                  continues: int = 0) -> None:
        """Arm a plan after its own checks; a refused plan is a FAULT (PlanRefused raised).
        A plan that `continues` another (its plan id) replaces it during the insertion instead
        (`_continue`)."""
        if continues:
            self._continue(plan, request, plan_id, continues)
            return
        with self.lock:
            if self.status.state in (EXECUTING, PAUSED):
                self._fault(FAULT_PLAN, "a new plan arrived during execution")
                raise PlanRefused(self.status.fault)
            if self.status.state == FAULT:
                raise PlanRefused(f"in FAULT ({self.status.fault}): call stop to acknowledge")
            measured = self.status.measured
            if measured is not None and measured.measured_depth > self.config.depth_tolerance:
                depth_mm = measured.measured_depth * 1e3
                reason = (
                    f"plan {plan_id} refused: the needle is inserted {depth_mm:.2f} mm and a plan "
                    "starts at the entry"
                )
                self._fault(FAULT_PLAN, reason)
                raise PlanRefused(reason)
            try:
                profile = self._check(plan, request)
            except PlanRefused as error:
                self._fault(FAULT_PLAN, f"plan {plan_id} refused: {error}")
                raise
            self.stream = CommandStream(profile, self.config)
            self.total_length = profile[-1].end_depth
            self.status = self._fresh_status(ARMED, plan_id)

    def _continue(self, plan: Plan, request: PlanRequest, plan_id: int, continues: int) -> None:
        """Take over a plan made during the insertion of plan `continues`: it must repeat the
        executing plan (force and twist at every depth) up to its splice depth, which the
        command must not have passed. EXECUTING goes straight on along the new plan, PAUSED
        stays paused, DONE becomes PAUSED (resume inserts further). Anything else is a FAULT."""
        with self.lock:
            state, stream = self.status.state, self.stream
            if state not in (EXECUTING, PAUSED, DONE) or stream is None \
                    or continues != self.status.plan_id:
                reason = (f"plan {plan_id} refused: it continues plan {continues}, but the driver "
                          f"is {STATE_NAMES[state]} with plan {self.status.plan_id}")
                self._fault(FAULT_PLAN, reason)
                raise PlanRefused(reason)
            try:
                profile = self._check(plan, request)
                _check_same_prefix(stream.profile, profile, plan.splice_depth)
                if stream.depth > plan.splice_depth + POSITION_TOLERANCE:
                    raise PlanRefused(
                        f"it takes over at {plan.splice_depth * 1e3:.3f} mm, and the command is "
                        f"already at {stream.depth * 1e3:.3f} mm")
            except PlanRefused as error:
                self._fault(FAULT_PLAN, f"plan {plan_id} refused: {error}")
                raise
            # Same segments up to the splice: the stream goes on from where it is.
            self.stream = CommandStream(profile, self.config, stream.depth, stream.force,
                                        stream.twist, stream.index, stream.driven)
            self.total_length = profile[-1].end_depth
            self.status.plan_id = plan_id
            if state == DONE:
                self.status.state = PAUSED

    def refuse(self, reason: str) -> None:
        """A plan that could not even be read: a FAULT like any refused plan."""
        with self.lock:
            self._fault(FAULT_PLAN, reason)

    def _check(self, plan: Plan, request: PlanRequest) -> list[SegmentDrive]:
        if not plan.ok:
            raise PlanRefused(f"status {plan.status}: {plan.reason}")
        try:
            bounds = curvature_bounds(request, self.model)
        except (ZeroDivisionError, TypeError, ValueError) as error:
            raise PlanRefused(f"bad request: {error}") from None
        problems = verify_plan(plan.segments, request, bounds)
        if problems:
            raise PlanRefused("verification failed: " + "; ".join(problems))
        try:
            profile = drive_profile(plan, self.model)
        except CurvatureOutOfRange as error:
            raise PlanRefused(f"force model: {error}") from None
        for i, drive in enumerate(profile):
            if abs(drive.force) > self.model.max_force:
                raise PlanRefused(f"segment {i}: needs {abs(drive.force):.3f} N > max force")
        if profile[-1].end_depth > self.max_depth:
            raise PlanRefused(
                f"plan length {profile[-1].end_depth:.4f} m exceeds the actuator's "
                f"{self.max_depth:.4f} m insertion range"
            )
        return profile

    def start(self) -> str:
        with self.lock:
            if self.status.state != ARMED:
                return f"cannot start in {STATE_NAMES[self.status.state]}"
            self.health = _Health(last_status_time=self.clock())
            self.status.state = EXECUTING
            return "executing"

    def pause(self) -> str:
        with self.lock:
            if self.status.state != EXECUTING:
                return f"cannot pause in {STATE_NAMES[self.status.state]}"
            self.status.state = PAUSED
            return "paused"

    def resume(self) -> str:
        with self.lock:
            if self.status.state != PAUSED:
                return f"cannot resume in {STATE_NAMES[self.status.state]}"
            self.status.state = EXECUTING
            return "executing"

    def stop(self) -> str:
        """Zero force, stop insertion, back to IDLE (also acknowledges a FAULT)."""
        with self.lock:
            self._send_command(0.0, self.status.commanded_depth, 0.0, MODE_SAFE_STOP)
            self.stream = None
            self.status = self._fresh_status(IDLE, self.status.plan_id)
            return "idle"

    def _fresh_status(self, state: int, plan_id: int) -> DriverStatusSnapshot:
        """A new snapshot that still knows where the needle is."""
        return DriverStatusSnapshot(
            state=state, plan_id=plan_id, measured=self.status.measured,
            commanded_depth=self.status.commanded_depth,
        )

    def emergency_stop(self) -> str:
        with self.lock:
            try:
                self.bus.send(self.protocol.emergency_stop(STOP_OPERATOR, self.counter.next()))
            except can.CanError:
                pass  # the safe-stop command below is tried as well
            self._fault(FAULT_EMERGENCY_STOP, "emergency stop")
            return "fault: emergency stop"

    # --- the command loop ----------------------------------------------------------------
    def tick(self, dt: float) -> None:
        """One command period: read status frames, check health, send the next command."""
        with self.lock:
            now = self.clock()
            self._read_frames(now)
            state = self.status.state
            if state in (EXECUTING, PAUSED, DONE):
                self._check_health(now)
            state = self.status.state
            if state in (EXECUTING, PAUSED, DONE) and self.stream is not None:
                if state == EXECUTING:
                    self._advance(now, dt)
                stream = self.stream
                if stream is None:  # the advance found a fault
                    return
                mode = MODE_INSERT if state == EXECUTING else MODE_HOLD
                self.status.segment_index = stream.driven
                self._send_command(stream.force, stream.depth, stream.twist, mode)
                self.status.progress = stream.depth / self.total_length
                self.status.segments_done = stream.index + (1 if self.status.state == DONE else 0)
            elif state in (IDLE, ARMED):
                self._send_command(0.0, self.status.commanded_depth, 0.0, MODE_IDLE)
            elif state == FAULT:
                # Keep saying it: a bus that refused the first safe stop may take a later one.
                self._send_command(0.0, self.status.commanded_depth, 0.0, MODE_SAFE_STOP)
            if now - self._last_heartbeat >= 1.0 / self.config.heartbeat_hz:
                self._last_heartbeat = now
                self._send(self.protocol.heartbeat(self.status.state, self.counter.next()))

    def _advance(self, now: float, dt: float) -> None:
        """Step the stream, paced by the actuator: the command never runs more than
        max_depth_lead ahead of the measured depth, and DONE needs the needle at the end."""
        stream, measured, c = self.stream, self.status.measured, self.config
        if measured is None:
            return
        lag = stream.depth - measured.measured_depth
        if lag <= c.max_depth_lead:
            self.health.behind_since = None
            if not stream.done:
                stream.step(dt)
        elif self.health.behind_since is None:
            self.health.behind_since = now
        elif now - self.health.behind_since > c.depth_stall_time:
            self._fault(
                FAULT_INSERTION,
                f"insertion stalled: the needle is {lag * 1e3:.2f} mm behind the command for "
                f"{c.depth_stall_time} s",
            )
            return
        if stream.done and abs(stream.depth - measured.measured_depth) <= c.depth_tolerance:
            self.status.state = DONE

    def _read_frames(self, now: float) -> None:
        while True:
            try:
                frame = self.bus.recv(timeout=0.0)
            except can.CanError as error:
                self._fault(FAULT_BUS, f"CAN receive failed: {error}")
                return
            if frame is None:
                return
            if frame.is_error_frame:
                self._fault(FAULT_BUS, "CAN error frame (bus error or bus-off)")
                continue
            if frame.arbitration_id != self.protocol.ids["ActuatorStatus"]:
                continue
            try:
                status = self.protocol.decode_status(frame)
            except ProtocolError as error:
                self._bad_frame(str(error))
                continue
            if status.counter == self.health.last_counter:
                self._bad_frame(f"stale alive counter {status.counter}")
                continue
            self.health.last_counter = status.counter
            self.health.bad_in_row = 0
            self.health.last_status_time = now
            self.status.measured = status

    def _bad_frame(self, reason: str) -> None:
        self.health.bad_in_row += 1
        if self.health.bad_in_row >= self.config.bad_frame_limit and \
                self.status.state in (EXECUTING, PAUSED):
            self._fault(FAULT_BAD_FRAMES, f"{self.health.bad_in_row} bad status frames in a row "
                                          f"({reason})")

    def _check_health(self, now: float) -> None:
        h, c = self.health, self.config
        if h.last_status_time is None or now - h.last_status_time > c.status_timeout:
            self._fault(FAULT_STATUS_TIMEOUT, f"no valid actuator status for {c.status_timeout} s")
            return
        measured = self.status.measured
        if measured is None:
            return
        if measured.state == ACTUATOR_FAULT:
            self._fault(FAULT_ACTUATOR, f"actuator reports fault code {measured.fault_code}")
            return
        if abs(measured.measured_force - self.status.commanded_force) > c.force_tolerance:
            h.off_force_since = h.off_force_since if h.off_force_since is not None else now
            if now - h.off_force_since > c.force_tolerance_time:
                self._fault(
                    FAULT_FORCE_TRACKING,
                    f"measured force {measured.measured_force:.3f} N is more than "
                    f"{c.force_tolerance} N from the command {self.status.commanded_force:.3f} N "
                    f"for {c.force_tolerance_time} s",
                )
        else:
            h.off_force_since = None

    def _fault(self, code: int, reason: str) -> None:
        if self.status.state == FAULT:
            return
        self.status.state, self.status.fault_code, self.status.fault = FAULT, code, reason
        self.stream = None
        self._send_command(0.0, self.status.commanded_depth, 0.0, MODE_SAFE_STOP)
        if code != FAULT_EMERGENCY_STOP:
            try:
                self.bus.send(self.protocol.emergency_stop(STOP_FAULT, self.counter.next()))
            except can.CanError:
                pass

    def _send_command(self, force: float, depth: float, twist: float, mode: int) -> None:
        """Check and send one command; a frame that fails the check is never sent."""
        if not all(math.isfinite(v) for v in (force, depth, twist)) or \
                abs(force) > self.model.max_force:
            if mode == MODE_SAFE_STOP:
                force, depth, twist = 0.0, 0.0, 0.0
            else:
                self._fault(FAULT_PLAN, f"refused to send force {force} N, depth {depth} m")
                return
        counter = self.counter.next()
        try:
            frame = self.protocol.command(force, depth, twist, mode, counter)
        except ProtocolError as error:
            self._fault(FAULT_PLAN, f"refused to send a command: {error}")
            return
        if self._send(frame):
            self.status.commanded_force, self.status.commanded_depth = force, depth
            self.status.frames_sent += 1
            self.status.max_abs_force = max(self.status.max_abs_force, abs(force))
            if self.on_command is not None:
                self.on_command(Command(force, depth, twist, mode, counter), self.status.plan_id,
                                self.status.segment_index)

    def _send(self, frame: can.Message) -> bool:
        try:
            self.bus.send(frame)
            return True
        except can.CanError as error:
            if self.status.state != FAULT:
                self.status.state = FAULT
                self.status.fault_code, self.status.fault = FAULT_SEND, f"CAN send failed: {error}"
                self.stream = None
            return False

    def snapshot(self) -> DriverStatusSnapshot:
        with self.lock:
            return DriverStatusSnapshot(**{k: getattr(self.status, k) for k in
                                           DriverStatusSnapshot.__dataclass_fields__})


@dataclass
class LoopStats:
    periods: int = 0
    missed: int = 0
    periods_s: list[float] = field(default_factory=list)


class CommandLoop(Worker):
    """Runs `driver.tick` every 1/command_rate_hz on its own thread, on absolute deadlines."""

    thread_name = "command-loop"

    def __init__(self, driver: Driver, record_periods: bool = False) -> None:
        super().__init__()
        self.driver = driver
        self.stats = LoopStats()
        self.record_periods = record_periods

    def _run(self) -> None:
        period = 1.0 / self.driver.config.command_rate_hz
        deadline = time.perf_counter()
        last = deadline
        while self._running.is_set():
            now = time.perf_counter()
            self.driver.tick(period)
            if self.record_periods:
                self.stats.periods_s.append(now - last)
            last = now
            self.stats.periods += 1
            deadline += period
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif -delay > period:
                missed = int(-delay / period)
                self.stats.missed += missed
                deadline += missed * period
