"""The driver node: plan in; tendon commands over CAN; status, diagnostics and services out.

A wiring diagram only: the state machine is needle_driver.driver, the command stream
needle_driver.stream, the bus and the simulated actuator needle_driver.bus and .simulator, the
parameters needle_driver.config.
"""

from __future__ import annotations

import sys
import time
import traceback

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from needle_msgs.msg import DriverStatus, TendonCommand
from needle_msgs.msg import Plan as PlanMsg
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from needle_driver.bus import BusError, TappedBus, open_bus, open_can_log
from needle_driver.codes import Fault
from needle_driver.config import DriverConfig, DriverSetup
from needle_driver.driver import Driver
from needle_driver.error_frames import BusState
from needle_driver.loop import CommandLoop, Inbox
from needle_driver.protocol import Protocol, ProtocolError
from needle_driver.simulator import ActuatorSimulator, parse_bus_faults
from needle_driver.stream import plan_size_problem
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.driver_state import DriverState
from needle_planner.model.force_model import CalibrationError, load_calibration
from needle_planner.model.plan import InputError
from needle_planner.ros import parameters
from needle_planner.ros.convert import plan_from_msg, plan_msg_prefix, request_from_plan_msg
from needle_planner.ros.spin import spin_until_stopped
from needle_planner.ros.topics import (
    DIAGNOSTICS,
    DRIVER_SERVICES,
    DRIVER_STATUS,
    PLAN,
    TENDON_COMMAND,
    UNKNOWN_NODE,
    profile,
    publishers_of,
    source_problem,
)

GRAPH_GRACE = 1.0  # s a plan waits for the graph to name a publisher it does not know yet


class DriverNode(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        parameters.declare(self, DriverSetup)
        parameters.declare(self, DriverConfig)
        self.command_pub = self.create_publisher(TendonCommand, TENDON_COMMAND.name,
                                                 profile(TENDON_COMMAND.qos))
        self.status_pub = self.create_publisher(DriverStatus, DRIVER_STATUS.name,
                                                profile(DRIVER_STATUS.qos))
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                     profile(DIAGNOSTICS.qos))
        self.driver: Driver | None = None
        self.simulator: ActuatorSimulator | None = None
        self.loop: CommandLoop | None = None
        self.setup_error = ""
        self.plans_ignored, self.ignored_reason = 0, ""
        setup = self.driver_setup = parameters.read(self, DriverSetup)
        # Plans are checked on the inbox's thread: neither the command loop nor the services
        # (stop, emergency_stop) wait for a check.
        self.inbox = Inbox(self._handle_plan, self._plan_superseded).start()
        try:
            self._open(setup, parameters.read(self, DriverConfig))
        except (BusError, CalibrationError, ProtocolError, ValueError) as error:
            self.setup_error = str(error)
            self.get_logger().error(f"driver not started: {error}")
        # Raw: the plan's bytes go to the inbox, which reads its size before building it.
        self.create_subscription(PlanMsg, PLAN.name, self.inbox.put, profile(PLAN.qos), raw=True)
        for name in DRIVER_SERVICES:
            self.create_service(Trigger, name, self._service(name))
        self.create_timer(1.0 / setup.status_rate_hz, self.publish_status)
        self.create_timer(1.0, self.publish_diagnostics)
        self._last_state = None

    def _open(self, setup: DriverSetup, config: DriverConfig) -> None:
        model = load_calibration(setup.calibration_file or default_calibration_path())
        protocol = Protocol(setup.dbc_file or None, setup.can_base_id or None)
        bus_faults = parse_bus_faults(setup.simulated_bus_faults)
        if setup.simulate_actuator and setup.interface == "virtual":
            self.simulator = ActuatorSimulator(setup.channel, protocol,
                                               bus_faults=bus_faults).start()
        elif bus_faults:
            self.get_logger().warn("simulated_bus_faults ignored: no simulated actuator on "
                                   f"{setup.interface}:{setup.channel}")
        listeners = [open_can_log(setup.can_log)] if setup.can_log else []
        bus = TappedBus(open_bus(setup.interface, setup.channel, protocol.receive_filters()),
                        listeners, setup.channel)
        self.driver = Driver(bus, model, config, protocol, on_command=self.publish_command)
        self.loop = CommandLoop(self.driver).start()
        self.get_logger().info(
            f"driver on {setup.interface}:{setup.channel} at {config.command_rate_hz:g} Hz"
            + (" with the simulated actuator" if self.simulator else "")
        )

    def _plan_superseded(self, dropped: bytes, newer: bytes) -> None:
        self.get_logger().warn(f"plan {_plan_id(dropped)} dropped before it was checked: plan "
                               f"{_plan_id(newer)} arrived after it")

    def _handle_plan(self, raw: bytes) -> None:
        try:
            self._take_plan(raw)
        except Exception:  # a defect must not take the inbox down
            self.get_logger().error("plan handling failed:\n" + traceback.format_exc())

    def _take_plan(self, raw: bytes) -> None:
        """A plan's bytes: from the trusted planner? small enough? then read, checked, armed."""
        if self.driver is None:
            self.get_logger().error(f"plan {_plan_id(raw)} ignored: {self.setup_error}")
            return
        untrusted = self._plan_source_problem()
        if untrusted:
            self.plans_ignored += 1
            self.ignored_reason = f"plan {_plan_id(raw)} ignored: {untrusted}"
            self.get_logger().error(self.ignored_reason)
            return
        try:
            plan_id, segments = plan_msg_prefix(raw)
            too_big = plan_size_problem(segments, self.driver.config, len(raw))
            if too_big:  # refused before anything builds its segments
                raise InputError(too_big)
            msg = deserialize_message(raw, PlanMsg)
        except Exception as error:  # noqa: BLE001 - whatever the bytes are, a refusal
            reason = f"plan {_plan_id(raw)} refused: {error}"
            self.driver.refuse(reason)
            self.get_logger().error(reason)
            return
        plan = plan_from_msg(msg)
        request = None
        if plan.ok:  # a plan that is not ok echoes what was wrong with its request: not read
            try:
                request = request_from_plan_msg(msg)
            except InputError as error:
                reason = f"plan {plan_id} refused: {error}"
                self.driver.refuse(reason)
                self.get_logger().error(reason)
                return
        ok, message = self.driver.receive_plan(plan, request, plan_id, msg.continues_plan_id)
        if ok:
            self.get_logger().info(message)
        elif self.driver.snapshot().state == DriverState.FAULT:
            self.get_logger().error(message)
        else:
            self.get_logger().warn(message)

    def _plan_source_problem(self) -> str | None:
        """topics.source_problem for the plan topic now; a publisher whose node the graph does
        not name yet (just discovered) is waited for, GRAPH_GRACE at most."""
        deadline = time.monotonic() + GRAPH_GRACE
        while True:
            publishers = publishers_of(self, PLAN)
            problem = source_problem(PLAN, publishers, self.driver_setup.trusted_planner)
            settled = publishers and not any(p.endswith(UNKNOWN_NODE) for p in publishers)
            if problem is None or settled or time.monotonic() > deadline:
                return problem
            time.sleep(0.05)

    def _service(self, name: str):
        def handle(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            if self.driver is None:
                response.success = False
                response.message = f"driver not started: {self.setup_error}"
                return response
            response.success, response.message = getattr(self.driver, name)()
            self.get_logger().info(f"{name}: {response.message}")
            self.publish_status()
            return response

        return handle

    def publish_command(self, command, plan_id: int, segment_index: int) -> None:
        if not self.context.ok():  # shutting down: the command went out, nobody listens
            return
        msg = TendonCommand(
            plan_id=plan_id, segment_index=segment_index, mode=command.mode,
            insertion_depth=command.insertion_depth, tendon_force=command.tendon_force,
            twist=command.twist, counter=command.counter,
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self.command_pub.publish(msg)
        except Exception:
            if self.context.ok():
                raise  # a real failure; while shutting down the context goes away under us

    def publish_status(self) -> None:
        msg = DriverStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.driver is None:
            msg.state, msg.fault_code = DriverState.FAULT, Fault.SETUP
            msg.fault = f"driver not started: {self.setup_error}"
            self.status_pub.publish(msg)
            return
        s = self.driver.snapshot()
        msg.state, msg.plan_id, msg.segment_index = s.state, s.plan_id, s.segment_index
        msg.progress, msg.commanded_depth = s.progress, s.commanded_depth
        msg.commanded_force = s.commanded_force
        if s.measured is not None:
            msg.measured_depth, msg.measured_force = s.measured.measured_depth, \
                s.measured.measured_force
            msg.measured_twist = s.measured.measured_twist
        msg.fault_code, msg.fault = s.fault_code, s.fault
        self.status_pub.publish(msg)
        if s.state != self._last_state:
            self._last_state = s.state
            if s.state == DriverState.FAULT:
                self.get_logger().error(f"FAULT: {s.fault}")
                self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if self.driver is None:
            level, message, values = DiagnosticStatus.ERROR, self.setup_error, []
        else:
            s = self.driver.snapshot()
            if s.state == DriverState.FAULT or s.bus_state == BusState.BUS_OFF:
                level = DiagnosticStatus.ERROR
            elif s.bus_state != BusState.ERROR_ACTIVE:  # warning, error-passive
                level = DiagnosticStatus.WARN
            else:
                level = DiagnosticStatus.OK
            message = s.state.name + (f": {s.fault}" if s.fault else "")
            if s.bus_state != BusState.ERROR_ACTIVE:
                message += f"; CAN {s.bus_state.name}"
            values = [
                KeyValue(key="state", value=s.state.name),
                KeyValue(key="plan_id", value=str(s.plan_id)),
                KeyValue(key="frames_sent", value=str(s.frames_sent)),
                KeyValue(key="max_abs_force_n", value=f"{s.max_abs_force:.3f}"),
                KeyValue(key="executing", value=str(s.state == DriverState.EXECUTING)),
            ]
            values += [KeyValue(key=key, value=str(getattr(s, key))) for key in (
                "frames_read", "frames_ignored", "bad_frames", "ticks_deferring", "send_retries",
                "error_frames", "last_bus_error")]
            values += [
                KeyValue(key="bus_state", value=s.bus_state.name),
                KeyValue(key="tx_error_count", value="" if s.tx_errors is None
                         else str(s.tx_errors)),
                KeyValue(key="rx_error_count", value="" if s.rx_errors is None
                         else str(s.rx_errors)),
            ]
            values.append(KeyValue(key="plans_ignored", value=str(self.plans_ignored)))
            if self.ignored_reason:
                values.append(KeyValue(key="last_ignored_plan", value=self.ignored_reason))
            if self.loop is not None:
                values.append(KeyValue(key="missed_periods", value=str(self.loop.stats.missed)))
        array = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name="needle_driver: driver", message=message, hardware_id="actuator",
            values=values)])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def shutdown(self) -> None:
        self.inbox.stop()
        if self.driver is not None:
            self.driver.stop()
        if self.loop is not None:
            self.loop.stop()
        if self.driver is not None:
            self.driver.bus.shutdown()
        if self.simulator is not None:
            self.simulator.stop()


def _plan_id(raw: bytes) -> str:
    """A plan message's id for a log line, or "?" when its bytes do not say."""
    try:
        return str(plan_msg_prefix(raw)[0])
    except InputError:
        return "?"


def main(args: list[str] | None = None) -> None:
    # A short switch interval keeps the command loop's thread on time while the inbox's thread
    # checks a plan in Python (set for the process, not by constructing a node).
    sys.setswitchinterval(0.001)
    rclpy.init(args=args)
    node = DriverNode()
    try:
        spin_until_stopped(node)
    except ExternalShutdownException:
        pass
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
