"""The driver node: plan in; tendon commands over CAN; status, diagnostics and services out.

A wiring diagram only: the state machine and the command stream are needle_driver.driver,
the bus and the simulated actuator needle_driver.bus.
"""

from __future__ import annotations

import traceback

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from needle_msgs.msg import DriverStatus, TendonCommand
from needle_msgs.msg import Plan as PlanMsg
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_srvs.srv import Trigger

from needle_driver.bus import ActuatorSimulator, BusError, TappedBus, open_bus, open_can_log
from needle_driver.driver import (
    EXECUTING,
    FAULT,
    FAULT_SETUP,
    STATE_NAMES,
    CommandLoop,
    Driver,
    DriverConfig,
    PlanRefused,
)
from needle_driver.protocol import Protocol, ProtocolError
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import CalibrationError, load_calibration
from needle_planner.model.plan import InputError
from needle_planner.ros.convert import plan_from_msg, request_from_plan_msg
from needle_planner.ros.planner_node import LATCHED
from needle_planner.ros.spin import spin_until_stopped

FLOAT_PARAMETERS = {
    # name: (default, low, high, description)
    "command_rate_hz": (100.0, 1.0, 2000.0, "Command frames per second"),
    "insertion_speed": (0.002, 1e-5, 0.02, "Insertion speed (m/s)"),
    "max_force_rate": (20.0, 0.1, 200.0, "Largest change of tendon force (N/s)"),
    "max_twist_rate": (1.0, 0.01, 10.0, "Largest change of ribbon twist (rad/s)"),
    "status_timeout": (0.1, 0.005, 5.0, "Actuator status silence that is a fault (s)"),
    "force_tolerance": (1.0, 0.01, 10.0, "Allowed |measured - commanded| force (N)"),
    "force_tolerance_time": (0.25, 0.001, 10.0, "How long the force may be off (s)"),
    "max_depth_lead": (0.0005, 1e-5, 0.01, "How far the command may run ahead of the needle (m)"),
    "depth_tolerance": (0.0001, 1e-5, 0.005, "Needle-to-end distance that counts as done (m)"),
    "depth_stall_time": (1.0, 0.01, 60.0, "How long the needle may stay too far behind (s)"),
    "status_rate_hz": (20.0, 1.0, 200.0, "driver_status messages per second"),
}


class DriverNode(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        self.declare_parameter("interface", "virtual", ParameterDescriptor(
            description="python-can interface: socketcan on hardware, virtual for simulation",
            read_only=True))
        self.declare_parameter("channel", "can0", ParameterDescriptor(
            description="CAN channel, e.g. can0", read_only=True))
        self.declare_parameter("simulate_actuator", True, ParameterDescriptor(
            description="Run the actuator simulator when the interface is virtual (ignored on a "
            "real bus)", read_only=True))
        self.declare_parameter("calibration_file", "", ParameterDescriptor(
            description="Calibration YAML; empty: bundled file", read_only=True))
        self.declare_parameter("dbc_file", "", ParameterDescriptor(
            description="CAN database; empty: bundled config/needle_can.dbc", read_only=True))
        self.declare_parameter("can_log", "", ParameterDescriptor(
            description="Write all CAN traffic to this file (.log candump, .asc); empty: none",
            read_only=True))
        self.declare_parameter("bad_frame_limit", 3, ParameterDescriptor(
            description="Consecutive bad status frames that are a fault", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=100, step=1)]))
        for name, (default, low, high, text) in FLOAT_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True,
                floating_point_range=[FloatingPointRange(from_value=low, to_value=high, step=0.0)]))

        self.command_pub = self.create_publisher(TendonCommand, "tendon_command", 100)
        self.status_pub = self.create_publisher(DriverStatus, "driver_status", 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.driver: Driver | None = None
        self.simulator: ActuatorSimulator | None = None
        self.loop: CommandLoop | None = None
        self.setup_error = ""
        try:
            self._open()
        except (BusError, CalibrationError, ProtocolError, ValueError) as error:
            self.setup_error = str(error)
            self.get_logger().error(f"driver not started: {error}")
        self.create_subscription(PlanMsg, "plan", self.on_plan, LATCHED)
        for name, handler in (("start", "start"), ("pause", "pause"), ("resume", "resume"),
                              ("stop", "stop"), ("emergency_stop", "emergency_stop")):
            self.create_service(Trigger, name, self._service(handler))
        rate = self.get_parameter("status_rate_hz").value
        self.create_timer(1.0 / rate, self.publish_status)
        self.create_timer(1.0, self.publish_diagnostics)
        self._last_state = None

    def _open(self) -> None:
        value = self.get_parameter
        calibration = value("calibration_file").value or str(default_calibration_path())
        model = load_calibration(calibration)
        protocol = Protocol(value("dbc_file").value or None)
        config = DriverConfig(
            **{name: value(name).value for name in FLOAT_PARAMETERS if name != "status_rate_hz"},
            bad_frame_limit=value("bad_frame_limit").value,
        )
        interface, channel = value("interface").value, value("channel").value
        if value("simulate_actuator").value and interface == "virtual":
            self.simulator = ActuatorSimulator(channel, protocol).start()
        listeners = [open_can_log(value("can_log").value)] if value("can_log").value else []
        bus = TappedBus(open_bus(interface, channel), listeners, channel)
        self.driver = Driver(bus, model, config, protocol, on_command=self.publish_command)
        self.loop = CommandLoop(self.driver).start()
        self.get_logger().info(
            f"driver on {interface}:{channel} at {config.command_rate_hz:g} Hz"
            + (" with the simulated actuator" if self.simulator else "")
        )

    def on_plan(self, msg: PlanMsg) -> None:
        if self.driver is None:
            self.get_logger().error(f"plan {msg.plan_id} ignored: {self.setup_error}")
            return
        plan = plan_from_msg(msg)
        if not plan.ok:
            self.get_logger().info(f"plan {msg.plan_id} not executable: {plan.reason}")
            if self.driver.snapshot().state == EXECUTING:
                # The request changed and cannot be met: the executing plan is no longer what
                # the console asks for. Hold here (force kept) until the operator decides.
                self.driver.pause()
                self.get_logger().warn(f"paused: plan {msg.plan_id} for the changed request is "
                                       f"not executable ({plan.reason})")
            return
        try:
            request = request_from_plan_msg(msg)
            self.driver.load_plan(plan, request, msg.plan_id, msg.continues_plan_id)
            if msg.continues_plan_id:
                self.get_logger().info(
                    f"plan {msg.plan_id} takes over from plan {msg.continues_plan_id} at "
                    f"{plan.splice_depth * 1e3:.3f} mm: {len(plan.segments)} segments")
            else:
                self.get_logger().info(f"plan {msg.plan_id} armed: {len(plan.segments)} segments")
        except (PlanRefused, InputError) as error:
            self.get_logger().error(f"plan {msg.plan_id} refused: {error}")
            if isinstance(error, InputError):
                self.driver.refuse(f"plan {msg.plan_id} refused: {error}")
        except Exception:  # a defect must not take the node down
            self.get_logger().error("plan handling failed:\n" + traceback.format_exc())

    def _service(self, name: str):
        def handle(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            if self.driver is None:
                response.success = False
                response.message = f"driver not started: {self.setup_error}"
                return response
            before = self.driver.snapshot().state
            response.message = getattr(self.driver, name)()
            after = self.driver.snapshot().state
            response.success = after != before or name in ("stop", "emergency_stop")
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
            msg.state, msg.fault_code = DriverStatus.STATE_FAULT, FAULT_SETUP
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
            if s.state == FAULT:
                self.get_logger().error(f"FAULT: {s.fault}")
                self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if self.driver is None:
            level, message, values = DiagnosticStatus.ERROR, self.setup_error, []
        else:
            s = self.driver.snapshot()
            level = DiagnosticStatus.ERROR if s.state == FAULT else DiagnosticStatus.OK
            message = f"{STATE_NAMES[s.state]}" + (f": {s.fault}" if s.fault else "")
            values = [
                KeyValue(key="state", value=STATE_NAMES[s.state]),
                KeyValue(key="plan_id", value=str(s.plan_id)),
                KeyValue(key="frames_sent", value=str(s.frames_sent)),
                KeyValue(key="max_abs_force_n", value=f"{s.max_abs_force:.3f}"),
                KeyValue(key="executing", value=str(s.state == EXECUTING)),
            ]
            if self.loop is not None:
                values.append(KeyValue(key="missed_periods", value=str(self.loop.stats.missed)))
        array = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name="needle_driver: driver", message=message, hardware_id="actuator",
            values=values)])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def shutdown(self) -> None:
        if self.driver is not None:
            self.driver.stop()
        if self.loop is not None:
            self.loop.stop()
        if self.driver is not None:
            self.driver.bus.shutdown()
        if self.simulator is not None:
            self.simulator.stop()


def main(args: list[str] | None = None) -> None:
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
