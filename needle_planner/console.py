"""needle-console: publish a scenario's waypoints and obstacles as the surgical console would,
wait for the planner's answer and print it.

Exit status: 0 plan ok, 1 plan invalid or infeasible, 2 usage or scenario file error, 3 no plan
within the timeout.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from needle_msgs.msg import ObstacleArray, WaypointList
from needle_msgs.msg import Plan as PlanMsg
from rclpy.node import Node

from needle_planner.plan import InputError
from needle_planner.planner_node import LATCHED
from needle_planner.report import plan_table
from needle_planner.ros_convert import obstacle_msgs, plan_from_msg, waypoint_list_msg
from needle_planner.scenario import load_scenario


class ConsoleNode(Node):
    """Publishes one request (latched) and keeps the plan that answers it."""

    def __init__(self) -> None:
        super().__init__("console")
        self.waypoints_pub = self.create_publisher(WaypointList, "waypoints", LATCHED)
        self.obstacles_pub = self.create_publisher(ObstacleArray, "obstacles", LATCHED)
        self.create_subscription(PlanMsg, "plan", self.on_plan, LATCHED)
        self.request: WaypointList | None = None
        self.answer: PlanMsg | None = None

    def send(self, waypoints: WaypointList, obstacles: ObstacleArray) -> None:
        stamp = self.get_clock().now().to_msg()
        waypoints.header.stamp = obstacles.header.stamp = stamp
        waypoints.header.frame_id = obstacles.header.frame_id = "world"
        self.request, self.answer = waypoints, None
        self.obstacles_pub.publish(obstacles)
        self.waypoints_pub.publish(waypoints)

    def on_plan(self, msg: PlanMsg) -> None:
        # The planner echoes the request's header: that pairs the answer with this request.
        if self.request is not None and msg.header.stamp == self.request.header.stamp:
            self.answer = msg


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="needle-console", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario YAML file")
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds to wait for a plan")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the received plan")
    args, ros_args = parser.parse_known_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except InputError as error:
        print(f"needle-console: {error}", file=sys.stderr)
        return 2
    rclpy.init(args=ros_args)
    node = ConsoleNode()
    try:
        obstacles = ObstacleArray(obstacles=obstacle_msgs(scenario.request))
        node.send(waypoint_list_msg(scenario.request), obstacles)
        print(f"published {len(scenario.request.waypoints)} waypoints from {args.scenario}")
        deadline = time.monotonic() + args.timeout
        while node.answer is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        if node.answer is None:
            print(f"needle-console: no plan within {args.timeout} s", file=sys.stderr)
            return 3
        plan = plan_from_msg(node.answer)
        print(plan_table(plan, f"plan {node.answer.plan_id} from the planner: {plan.status}"))
        if args.plot:
            from needle_planner.plot import plot_plans

            plot_plans([(args.scenario, scenario.request, plan)], args.plot)
            print(f"plot written to {args.plot}")
        return 0 if plan.ok else 1
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
