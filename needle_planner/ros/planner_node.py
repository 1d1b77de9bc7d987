"""The planner node: waypoints and obstacles in; plan, path, markers and diagnostics out.

A wiring diagram only: the planning is needle_planner.search.planner.plan_request.
"""

from __future__ import annotations

import math
import traceback

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from needle_msgs.msg import DriverStatus, ObstacleArray, WaypointList
from needle_msgs.msg import Plan as PlanMsg
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from needle_planner.collision.polygon import convex_hull
from needle_planner.collision.polyhedron import polyhedron_hull
from needle_planner.geometry.segments import sample_segment
from needle_planner.model.config_files import default_calibration_path
from needle_planner.model.force_model import CalibrationError, load_calibration
from needle_planner.model.objective import CostWeights
from needle_planner.model.plan import STATUS_INVALID_INPUT, Plan, failed
from needle_planner.ros.convert import plan_msg, plan_waypoint_list, point_msg, pose_msg
from needle_planner.ros.spin import spin_until_stopped

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def curvature_colour(curvature: float, limit: float) -> ColorRGBA:
    """Blue for the most negative curvature, grey for straight, red for the most positive."""
    t = max(-1.0, min(1.0, curvature / limit)) if limit > 0.0 else 0.0
    if t >= 0.0:
        return ColorRGBA(r=0.7 + 0.3 * t, g=0.7 * (1.0 - t), b=0.7 * (1.0 - t), a=1.0)
    return ColorRGBA(r=0.7 * (1.0 + t), g=0.7 * (1.0 + t), b=0.7 - 0.3 * t, a=1.0)


def _range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


FLOAT_PARAMETERS = {
    # name: (default, low, high, description)
    "insertion_force": (CostWeights.insertion_force, 0.0, 100.0,
                        "Force to advance the needle through tissue (N), for the work cost"),
    "curvature_change_cost": (CostWeights.curvature_change, 0.0, 100.0,
                              "Cost of one curvature change (J) when choosing between paths"),
    "twist_cost": (CostWeights.twist, 0.0, 100.0,
                   "Cost of one twist of the ribbon (J) when choosing between paths"),
    "path_step": (0.0005, 1e-5, 0.01, "Spacing of the poses in plan_path (m)"),
    "replan_lead": (0.001, 0.0, 0.05,
                    "Insertion (m) the driver makes, while executing, before a plan made during "
                    "the insertion reaches it: the new plan takes over this far ahead of the "
                    "driver's commanded depth"),
    "driver_status_timeout": (1.0, 0.05, 60.0,
                              "Age (s) after which the latest driver_status no longer counts: "
                              "plans then start at the entry"),
}
# Driver states in which the needle is inserted along the plan the driver names.
INSERTED = (DriverStatus.STATE_EXECUTING, DriverStatus.STATE_PAUSED, DriverStatus.STATE_DONE)
RECENT_PLANS = 16  # ok plans kept by id, for continuing the one the driver executes


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("planner")
        self.declare_parameter(
            "calibration_file",
            "",
            ParameterDescriptor(
                description="Calibration YAML of the curvature-force model; empty: bundled file",
                read_only=True,
            ),
        )
        for name, (default, low, high, text) in FLOAT_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, floating_point_range=_range(low, high)))
        self.declare_parameter("mode", "lookahead", ParameterDescriptor(
            description="Planning mode: lookahead (greedy, fast) or optimal (every exit "
                        "heading chosen for the whole plan's cost); another value answers "
                        "every request with invalid_input"))
        calibration = self.get_parameter("calibration_file").value or str(
            default_calibration_path()
        )
        try:
            self.model = load_calibration(calibration)
            self.calibration_error = ""
        except CalibrationError as error:
            # Keep running: every plan answers with the reason until the node is restarted.
            self.model = None
            self.calibration_error = f"calibration: {error}"
            self.get_logger().error(self.calibration_error)
        if self.model is not None and self.model.example:
            self.get_logger().warn(
                f"calibration {calibration} holds example values, not a device calibration"
            )
        self.plan_id = 0
        self.waypoints: WaypointList | None = None
        self.obstacles: ObstacleArray = ObstacleArray()
        self.published: dict[int, tuple] = {}  # plan id -> (Plan, waypoints it was made for)
        self.driver_status: DriverStatus | None = None
        self.driver_status_time = 0.0  # s, on this node's clock

        self.plan_pub = self.create_publisher(PlanMsg, "plan", LATCHED)
        self.path_pub = self.create_publisher(Path, "plan_path", LATCHED)
        self.marker_pub = self.create_publisher(MarkerArray, "plan_markers", LATCHED)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.create_subscription(WaypointList, "waypoints", self.on_waypoints, LATCHED)
        self.create_subscription(ObstacleArray, "obstacles", self.on_obstacles, LATCHED)
        self.create_subscription(DriverStatus, "driver_status", self.on_driver_status, 10)
        self.get_logger().info("planner ready: waiting for waypoints")

    def weights(self) -> CostWeights:
        return CostWeights(
            insertion_force=self.get_parameter("insertion_force").value,
            curvature_change=self.get_parameter("curvature_change_cost").value,
            twist=self.get_parameter("twist_cost").value,
        )

    def on_waypoints(self, msg: WaypointList) -> None:
        self.waypoints = msg
        self.replan()

    def on_obstacles(self, msg: ObstacleArray) -> None:
        changed = msg.obstacles != self.obstacles.obstacles
        self.obstacles = msg
        if changed and self.waypoints is not None:
            self.replan()

    def on_driver_status(self, msg: DriverStatus) -> None:
        self.driver_status = msg
        self.driver_status_time = self.seconds()

    def seconds(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def executing(self):
        """(plan id, plan, its waypoints, depth to take over at) of the plan along which the
        driver has the needle inserted, from its latest fresh status; None when it has none."""
        status = self.driver_status
        if status is None or status.state not in INSERTED or status.commanded_depth <= 0.0:
            return None
        if self.seconds() - self.driver_status_time > \
                self.get_parameter("driver_status_timeout").value:
            return None
        if status.plan_id not in self.published:
            return None  # not one of this planner's plans (or long gone): the driver decides
        plan, waypoints = self.published[status.plan_id]
        depth = status.commanded_depth
        if status.state == DriverStatus.STATE_EXECUTING:
            depth += self.get_parameter("replan_lead").value
        # The needle stops at the plan's end: a take-over cannot lie beyond it.
        return status.plan_id, plan, waypoints, min(depth, plan.metrics.length)

    def replan(self) -> None:
        msg = self.waypoints
        executing = self.executing()
        try:
            plan = self.plan(msg, executing)
        except Exception:  # a defect must not take the node down; say so loudly instead
            self.get_logger().error("planning failed:\n" + traceback.format_exc())
            plan = failed(STATUS_INVALID_INPUT, "internal planner error (see the planner log)")
        self.plan_id += 1
        continues = executing[0] if executing is not None and plan.ok else 0
        self.plan_pub.publish(plan_msg(plan, self.plan_id, msg, list(self.obstacles.obstacles),
                                       continues))
        if plan.ok:
            self.published[self.plan_id] = (plan, tuple((p.x, p.y, p.z) for p in msg.points))
            for old in sorted(self.published)[:-RECENT_PLANS]:
                del self.published[old]
        self.publish_views(plan, msg)
        self.publish_diagnostics(plan, continues)

    def plan(self, msg: WaypointList, executing=None) -> Plan:
        if self.model is None:
            return failed(STATUS_INVALID_INPUT, self.calibration_error)
        return plan_waypoint_list(msg, list(self.obstacles.obstacles), self.model,
                                  self.weights(), self.get_parameter("mode").value,
                                  None if executing is None else executing[1:])

    def publish_views(self, plan: Plan, msg: WaypointList) -> None:
        header = Header(frame_id=msg.header.frame_id, stamp=self.get_clock().now().to_msg())
        path = Path(header=header)
        step = self.get_parameter("path_step").value
        for segment in plan.segments:
            for position, orientation in sample_segment(segment, step):
                path.poses.append(PoseStamped(header=header, pose=pose_msg(position, orientation)))
        self.path_pub.publish(path)

        markers = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])
        waypoints = Marker(header=header, ns="waypoints", id=0, type=Marker.SPHERE_LIST)
        waypoints.scale.x = waypoints.scale.y = waypoints.scale.z = 0.0015
        waypoints.color = ColorRGBA(r=0.2, g=0.8, b=0.2, a=1.0)
        waypoints.points = [p for p in msg.points if all(map(math.isfinite, (p.x, p.y, p.z)))]
        waypoints.pose.orientation.w = 1.0
        markers.markers.append(waypoints)
        for j, obstacle in enumerate(self.obstacles.obstacles):
            markers.markers.append(obstacle_marker(header, j, obstacle))
        limit = plan.metrics.max_curvature
        for i, segment in enumerate(plan.segments):
            line = Marker(header=header, ns="segments", id=i, type=Marker.LINE_STRIP)
            line.scale.x = 0.0005
            line.pose.orientation.w = 1.0
            line.color = curvature_colour(segment.curvature, limit)
            line.points = [point_msg(p) for p, _ in sample_segment(segment, step)]
            markers.markers.append(line)
        self.marker_pub.publish(markers)

    def publish_diagnostics(self, plan: Plan, continues: int = 0) -> None:
        level = DiagnosticStatus.OK if plan.ok else DiagnosticStatus.WARN
        status = DiagnosticStatus(
            level=level,
            name="needle_planner: plan",
            message="plan ok" if plan.ok else f"{plan.status}: {plan.reason}",
            hardware_id="planner",
            values=[
                KeyValue(key="plan_id", value=str(self.plan_id)),
                KeyValue(key="status", value=plan.status),
                KeyValue(key="segments", value=str(len(plan.segments))),
                KeyValue(key="length_m", value=f"{plan.metrics.length:.6f}"),
                KeyValue(key="planning_time_s", value=f"{plan.metrics.planning_time_s:.6f}"),
                KeyValue(key="continues_plan_id", value=str(continues)),
                KeyValue(key="splice_depth_m", value=f"{plan.splice_depth:.6f}"),
            ],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)
        if plan.ok:
            during = (f", continuing plan {continues} from {plan.splice_depth * 1e3:.3f} mm"
                      if continues else "")
            self.get_logger().info(
                f"plan {self.plan_id}: {len(plan.segments)} segments, "
                f"{plan.metrics.length * 1e3:.1f} mm{during}"
            )
        else:
            self.get_logger().warn(f"plan {self.plan_id}: {plan.status}: {plan.reason}")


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


def obstacle_marker(header: Header, j: int, obstacle) -> Marker:
    """A polyhedron's hull as triangles (3D), else a polygon's hull outline in its plane."""
    vertices = [(v.x, v.y, v.z) for v in obstacle.vertices]
    if any(z != 0.0 for _, _, z in vertices):
        try:
            solid = polyhedron_hull(vertices)
        except ValueError:
            solid = None
        if solid is not None:
            marker = Marker(header=header, ns="obstacles", id=j, type=Marker.TRIANGLE_LIST)
            marker.scale.x = marker.scale.y = marker.scale.z = 1.0
            marker.pose.orientation.w = 1.0
            marker.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.6)
            marker.points = [point_msg(solid.vertices[i]) for tri in solid.triangles for i in tri]
            return marker
    outline = Marker(header=header, ns="obstacles", id=j, type=Marker.LINE_STRIP)
    outline.scale.x = 0.0003
    outline.pose.orientation.w = 1.0
    outline.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=1.0)
    hull = convex_hull(sorted({(x, y) for x, y, _ in vertices}))
    outline.points = [point_msg((x, y, 0.0)) for x, y in hull + hull[:1]]
    return outline
