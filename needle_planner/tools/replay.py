"""needle-replay: publish a recording's messages with their recorded timing and QoS.

    needle-replay BAG [--rate R] [--topics T ...] [--loop] [--start-offset S]
                            [--allow-commands | --namespace NS]

Plays rosbag2 bags (a directory with metadata.yaml) and MCAP files in the ROS 2 profile written
by needle-record, ros2 bag or any rosbag2-style writer (serialized CDR, never decoded), under
the fully qualified names they were recorded with. Each topic is published with the QoS it was
recorded with, so latched topics stay latched.

A replay never commands the robot by default: it publishes only the topics that show what
happened (plan_path, plan_markers, diagnostics) and leaves out, naming them, every other
topic: waypoints and obstacles (a live planner would plan), plan (a live driver would arm, or
fault mid-insertion), driver_status (a live planner replans from it), tendon_command (the
actuator's commands) and any topic the suite does not define. It never calls a service.
--allow-commands plays them all into the live graph; --namespace NS plays them all under NS
(/NS/plan ...), where only nodes started in NS hear them.

The whole file is checked first: a damaged file is refused naming the file and the damage; a
file without its footer (a killed recorder's) is played up to its last whole record, the cut
named. Exit status: 0 played, 2 the file or a topic cannot be played at all.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.exceptions import InvalidNamespaceException
from rclpy.node import Node
from rclpy.validate_namespace import validate_namespace

from needle_planner.io.recording import RecordingError, read_recording
from needle_planner.ros.spin import stop_on_signals
from needle_planner.ros.topics import ROSOUT, VIEWS, message_class, profile, recorded_qos
from needle_planner.tools.progress import ProgressBar

_VIEWS = {topic.name for topic in VIEWS}
_VIEW_NAMES = ", ".join(topic.name for topic in VIEWS)
HOLD = 1.0  # s the publishers stay up after the last message, for late latched subscribers


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="needle-replay", description=__doc__.split("\n\n")[0],
                                     epilog=__doc__.split("\n\n")[3])
    parser.add_argument("file", help="recording: a bag directory or an .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    parser.add_argument("--loop", action="store_true", help="play again from the start")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of the recording")
    parser.add_argument("--wait", type=float, default=2.0, metavar="S",
                        help="longest wait for every topic's first subscriber (default 2 s)")
    commands = parser.add_mutually_exclusive_group()
    commands.add_argument("--allow-commands", action="store_true",
                          help="also play the topics that command a live planner or driver "
                          "(waypoints, obstacles, plan, driver_status, tendon_command) and "
                          f"those the suite does not define; by default only {_VIEW_NAMES}")
    commands.add_argument("--namespace", metavar="NS",
                          help="play every topic under NS (/NS/plan ...), out of reach of the "
                          "nodes outside NS")
    return parser


def replayed_name(topic: str, namespace: str | None, allow_commands: bool) -> str | None:
    """The name a recorded topic is published under: under `namespace` when given; else its own
    if it is a view or `allow_commands`; else None: left out, it may command the robot."""
    relative = topic.lstrip("/")
    if namespace is not None:
        return f"{namespace.rstrip('/')}/{relative}"
    if allow_commands or relative in _VIEWS:
        return topic
    return None


def _namespace(text: str | None) -> str | None:
    """--namespace as an absolute ROS namespace; ValueError naming it when it is none or "/"."""
    if text is None:
        return None
    namespace = "/" + text.strip("/")
    try:
        validate_namespace(namespace)
    except InvalidNamespaceException as error:
        raise ValueError(f"--namespace {text!r}: not a ROS namespace ({error})") from None
    if namespace == "/":
        raise ValueError("--namespace: give a namespace other than the root")
    return namespace


def _messages(args) -> tuple[int, list]:
    """(where playing starts: ns of log time, the recording's messages to play: of --topics,
    of the topics played (named when left out), from --start-offset on); RecordingError when
    there are none, its problems printed."""
    problems: list[str] = []
    messages = read_recording(args.file, set(args.topics) if args.topics else None, problems)
    for problem in problems:
        print(f"needle-replay: {problem}", file=sys.stderr)
    left_out = sorted({m.topic for m in messages
                       if replayed_name(m.topic, args.namespace, args.allow_commands) is None})
    commands = [t for t in left_out if t.lstrip("/") != ROSOUT.name]
    if commands:
        print(f"needle-replay: {args.file}: left out {', '.join(commands)}: they may command "
              "a live planner or driver (--allow-commands or --namespace NS plays them)",
              file=sys.stderr)
    if len(commands) < len(left_out):
        print(f"needle-replay: {args.file}: left out /{ROSOUT.name}: the recorded log would "
              "read as the live nodes' (--allow-commands or --namespace NS plays it)",
              file=sys.stderr)
    messages = [m for m in messages if m.topic not in left_out]
    if not messages:
        raise RecordingError(f"{args.file}: no message to play")
    start = messages[0].log_time_ns + int(args.start_offset * 1e9)
    messages = [m for m in messages if m.log_time_ns >= start]
    if not messages:
        raise RecordingError(f"{args.file}: nothing after --start-offset {args.start_offset:g} s")
    return start, messages


def _publishers(node: Node, messages, file, namespace: str | None = None,
                allow_commands: bool = False) -> dict:
    """A publisher per topic, under its replayed name, with the QoS it was recorded with; None
    for a type that is not installed (named)."""
    publishers = {}
    for message in messages:
        if message.topic in publishers:
            continue
        try:
            kind = message_class(message.type_name)
        except ValueError as error:
            print(f"needle-replay: {file}: topic {message.topic}: {error}; skipped",
                  file=sys.stderr)
            publishers[message.topic] = None
            continue
        name = replayed_name(message.topic, namespace, allow_commands)
        if name is None:  # _messages left it out
            raise RecordingError(f"{file}: topic {message.topic} may command the robot")
        publisher = node.create_publisher(kind, name,
                                          profile(recorded_qos(message.topic, message.qos)))
        # What it resolves to after any --ros-args remapping must still be out of reach.
        resolved = publisher.topic_name
        if (not resolved.startswith(f"{namespace}/") if namespace is not None else
                not allow_commands and resolved.rsplit("/", 1)[-1] not in _VIEWS):
            raise ValueError(f"topic {message.topic} is remapped to {resolved}, which may "
                             "command the robot: give --allow-commands to play it there")
        publishers[message.topic] = publisher
    return publishers


def _play(node: Node, publishers, start: int, messages, args, stopping) -> int:
    """Publish the messages at their recorded times from `start` (ns), scaled by --rate, again
    with --loop, until done or asked to stop; the messages published."""
    span = max(messages[-1].log_time_ns - start, 1)
    bar = ProgressBar("replay", sys.stderr)
    played = 0
    while not stopping:
        began = time.monotonic()
        for message in messages:
            due = began + (message.log_time_ns - start) / 1e9 / args.rate
            while not stopping and time.monotonic() < due:
                rclpy.spin_once(node, timeout_sec=min(0.05, max(0.0, due - time.monotonic())))
            if stopping:
                break
            publisher = publishers[message.topic]
            if publisher is not None:
                publisher.publish(message.data)
                played += 1
            elapsed = (message.log_time_ns - start) / 1e9
            bar.show((message.log_time_ns - start) / span,
                     f"{elapsed:7.2f} / {span / 1e9:.2f} s  {played} messages")
        if not args.loop:
            break
    bar.close()
    return played


def main(argv: list[str] | None = None) -> int:
    args, ros_args = _parser().parse_known_args(argv)
    if not (args.rate > 0.0) or args.start_offset < 0.0:
        print("needle-replay: --rate must be > 0 and --start-offset >= 0", file=sys.stderr)
        return 2
    try:
        args.namespace = _namespace(args.namespace)
    except ValueError as error:
        print(f"needle-replay: {error}", file=sys.stderr)
        return 2
    try:
        start, messages = _messages(args)
    except RecordingError as error:
        print(f"needle-replay: {error}", file=sys.stderr)
        return 2
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = Node("needle_replay")
    stopping = stop_on_signals()
    try:
        try:
            publishers = _publishers(node, messages, args.file, args.namespace,
                                     args.allow_commands)
        except ValueError as error:
            print(f"needle-replay: {args.file}: {error}", file=sys.stderr)
            return 2
        # Volatile messages sent before a subscriber is matched are lost: wait a little.
        waited = time.monotonic() + args.wait
        while time.monotonic() < waited and not stopping and not all(
                p is None or p.get_subscription_count() > 0 for p in publishers.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        played = _play(node, publishers, start, messages, args, stopping)
        held = time.monotonic() + HOLD
        while not stopping and time.monotonic() < held:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print(f"needle-replay: {played} messages from {args.file}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
