"""The planner node: waypoints and obstacles in; plan, path, markers and diagnostics out.

A wiring diagram only: what to plan and when is needle_planner.replanning.ReplanningSession,
the planning needle_planner.search.planner, the views needle_planner.ros.views.
"""

from __future__ import annotations

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Path
from needle_msgs.msg import DriverStatus, ObstacleArray, WaypointList
from needle_msgs.msg import Plan as PlanMsg
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import CalibrationError, load_calibration
from needle_planner.model.limits import RequestLimits
from needle_planner.model.plan import InputError
from needle_planner.model.settings import SettingError
from needle_planner.replanning import PlannerSettings, Published, ReplanningSession
from needle_planner.ros import parameters
from needle_planner.ros.convert import obstacle_vertices, plan_msg, request_from_msg
from needle_planner.ros.spin import Stopping, interruptible, spin_until_stopped
from needle_planner.ros.topics import (
    DIAGNOSTICS,
    DRIVER_STATUS,
    OBSTACLES,
    PLAN,
    PLAN_MARKERS,
    PLAN_PATH,
    UNKNOWN_NODE,
    WAYPOINTS,
    offered,
    profile,
    publishers_of,
    source_problem,
)
from needle_planner.ros.views import markers_cdr, path_cdr
from needle_planner.search.validate import size_problem

MARKER_PERIOD = 0.05  # s: plan_markers at most this often, for the latest plan


class PlannerNode(Node):
    def __init__(self, **node_options) -> None:
        super().__init__("planner", **node_options)
        parameters.declare(self, PlannerSettings)
        parameters.declare(self, RequestLimits)
        calibration = self.get_parameter("calibration_file").value or str(
            default_calibration_path()
        )
        try:
            model, error = load_calibration(calibration), ""
        except CalibrationError as failure:
            # Keep running: every plan answers with the reason until the node is restarted.
            model, error = None, f"calibration: {failure}"
            self.get_logger().error(error)
        if model is not None and model.example:
            self.get_logger().warn(
                f"calibration {calibration} holds example values, not a device calibration"
            )
        self.session = ReplanningSession(model, error)
        self.trusted_driver = self.get_parameter("trusted_driver").value
        self.statuses_ignored, self.ignored_reason = 0, ""
        self.waypoints: WaypointList | None = None
        self.obstacles: ObstacleArray = ObstacleArray()

        # With the plan topic's liveliness lease: the driver hears when this node is lost.
        self.plan_pub = self.create_publisher(PlanMsg, PLAN.name, offered(PLAN))
        self.path_pub = self.create_publisher(Path, PLAN_PATH.name, profile(PLAN_PATH.qos))
        self.marker_pub = self.create_publisher(MarkerArray, PLAN_MARKERS.name,
                                                profile(PLAN_MARKERS.qos))
        self.pending_markers = None
        self.create_timer(MARKER_PERIOD, self.publish_markers)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                     profile(DIAGNOSTICS.qos))
        self.create_subscription(WaypointList, WAYPOINTS.name, self.on_waypoints,
                                 profile(WAYPOINTS.qos))
        self.create_subscription(ObstacleArray, OBSTACLES.name, self.on_obstacles,
                                 profile(OBSTACLES.qos))
        self.create_subscription(DriverStatus, DRIVER_STATUS.name, self.on_driver_status,
                                 profile(DRIVER_STATUS.qos))
        self.get_logger().info("planner ready: waiting for waypoints")

    def on_waypoints(self, msg: WaypointList) -> None:
        self.waypoints = msg
        self.replan()

    def on_obstacles(self, msg: ObstacleArray) -> None:
        self.obstacles = msg
        if self.session.receive_obstacles(obstacle_vertices(msg.obstacles)):
            self.replan()

    def on_driver_status(self, msg: DriverStatus) -> None:
        """The driver's state, where replanning starts from; ignored (and said so, once per
        cause) unless the trusted driver is driver_status' one publisher."""
        publishers = publishers_of(self, DRIVER_STATUS)
        problem = source_problem(DRIVER_STATUS, publishers, self.trusted_driver)
        if problem:
            self.statuses_ignored += 1
            # A publisher just discovered has no node name yet: not worth an ERROR.
            news = problem != self.ignored_reason and not any(
                p.endswith(UNKNOWN_NODE) for p in publishers)
            if news:
                self.get_logger().error(f"driver_status ignored: {problem}")
            self.ignored_reason = problem
            return
        self.ignored_reason = ""
        self.session.driver_status(msg.state, msg.plan_id, msg.commanded_depth, self.seconds())

    def seconds(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def replan(self) -> None:
        msg, obstacles = self.waypoints, list(self.obstacles.obstacles)
        limits = RequestLimits()
        try:
            settings = parameters.read(self, PlannerSettings)
            limits = parameters.read(self, RequestLimits)
        except SettingError as error:
            published = self.session.refuse(f"parameter {error}")
        else:
            try:
                request = request_from_msg(msg, obstacles)
            except InputError as error:
                request = error
            try:
                with interruptible():  # a SIGINT or SIGTERM stops a long search at once
                    published = self.session.plan(request, self.seconds(), settings, limits)
            except Stopping:
                self.get_logger().info("shutting down: the plan in hand is abandoned")
                return
        if published.defect:
            self.get_logger().error("planning failed:\n" + published.defect)
        detour = self.get_parameter("detour_warning_ratio").value
        # A request over the limits is echoed and drawn without its waypoints and obstacles:
        # its refusal says what was wrong, and a huge echo would be refused unread downstream.
        within = size_problem(len(msg.points), [len(o.vertices) for o in obstacles],
                              limits) is None
        points, obstacles = (msg.points, obstacles) if within else ([], [])
        echo = msg if within else WaypointList(header=msg.header, entry=msg.entry,
                                               min_radius=msg.min_radius, margin=msg.margin)
        self.plan_pub.publish(plan_msg(published.plan, published.plan_id, echo, obstacles,
                                       published.continues))
        header = Header(frame_id=msg.header.frame_id, stamp=self.get_clock().now().to_msg())
        step = self.get_parameter("path_step").value
        self.path_pub.publish(path_cdr(published.plan, header, step))
        # Markers are the slow view (a Marker per segment, a Point per sample): built from a
        # timer, for the latest plan only, so a request arriving now is not queued behind them.
        self.pending_markers = (published.plan, header, points, obstacles, step)
        self.publish_diagnostics(published, detour)

    def publish_markers(self) -> None:
        """The latest plan's markers, if they are not out yet (plans in between are skipped)."""
        if self.pending_markers is not None:
            pending, self.pending_markers = self.pending_markers, None
            self.marker_pub.publish(markers_cdr(*pending))

    def publish_diagnostics(self, published: Published, detour_ratio: float) -> None:
        plan, continues = published.plan, published.continues
        ratio = plan.metrics.polyline_ratio
        detour = plan.ok and ratio > detour_ratio
        message = f"{plan.status}: {plan.reason}" if not plan.ok else (
            f"plan ok, but a detour: {ratio:.2f} times the waypoint polyline (over "
            f"{detour_ratio:g})" if detour else "plan ok")
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if plan.ok and not detour else DiagnosticStatus.WARN,
            name="needle_planner: plan",
            message=message,
            hardware_id="planner",
            values=[
                KeyValue(key="plan_id", value=str(published.plan_id)),
                KeyValue(key="status", value=plan.status),
                KeyValue(key="segments", value=str(len(plan.segments))),
                KeyValue(key="length_m", value=f"{plan.metrics.length:.6f}"),
                KeyValue(key="polyline_ratio", value=f"{ratio:.4f}"),
                KeyValue(key="planning_time_s", value=f"{plan.metrics.planning_time_s:.6f}"),
                KeyValue(key="continues_plan_id", value=str(continues)),
                KeyValue(key="splice_depth_m", value=f"{plan.splice_depth:.6f}"),
                KeyValue(key="driver_statuses_ignored", value=str(self.statuses_ignored)),
            ],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)
        if plan.ok:
            during = (f", continuing plan {continues} from {plan.splice_depth * 1e3:.3f} mm"
                      if continues else "")
            self.get_logger().info(
                f"plan {published.plan_id}: {len(plan.segments)} segments, "
                f"{plan.metrics.length * 1e3:.1f} mm{during}"
            )
            if detour:
                self.get_logger().warn(f"plan {published.plan_id}: {message}")
        else:
            self.get_logger().warn(f"plan {published.plan_id}: {plan.status}: {plan.reason}")


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = PlannerNode()
    try:
        spin_until_stopped(node)
    except ExternalShutdownException:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
