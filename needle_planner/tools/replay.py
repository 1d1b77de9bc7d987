"""needle-replay: publish a recording's messages with their recorded timing and QoS.

    needle-replay FILE.mcap [--rate R] [--topics T ...] [--loop] [--start-offset S]

Plays MCAP files in the ROS 2 profile written by needle-record, ros2 bag or any rosbag2-style
writer (serialized CDR, never decoded). Each topic is published with the QoS it was recorded
with, so latched topics stay latched. A file cut short is played up to its last readable record,
and the problem is printed naming the file. Exit status: 0 played, 2 the file or a topic cannot
be played at all.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.node import Node

from needle_planner.io.recording import RecordingError, read_recording
from needle_planner.ros.spin import stop_on_signals
from needle_planner.ros.topics import message_class, profile, recorded_qos
from needle_planner.tools.progress import ProgressBar

HOLD = 1.0  # s the publishers stay up after the last message, for late latched subscribers


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="needle-replay", description=__doc__.split("\n\n")[0])
    parser.add_argument("file", help="recording (.mcap)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    parser.add_argument("--loop", action="store_true", help="play again from the start")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of the recording")
    parser.add_argument("--wait", type=float, default=2.0, metavar="S",
                        help="longest wait for every topic's first subscriber (default 2 s)")
    return parser


def _messages(args) -> tuple[int, list]:
    """(where playing starts: ns of log time, the recording's messages to play: of --topics,
    from --start-offset on); RecordingError when there are none, its problems printed."""
    problems: list[str] = []
    messages = list(read_recording(args.file, set(args.topics) if args.topics else None,
                                   problems))
    for problem in problems:
        print(f"needle-replay: {problem}", file=sys.stderr)
    if not messages:
        raise RecordingError(f"{args.file}: no message to play")
    start = messages[0].log_time_ns + int(args.start_offset * 1e9)
    messages = [m for m in messages if m.log_time_ns >= start]
    if not messages:
        raise RecordingError(f"{args.file}: nothing after --start-offset {args.start_offset:g} s")
    return start, messages


def _publishers(node: Node, messages, file) -> dict:
    """A publisher per topic, with the QoS it was recorded with; None for a type that is not
    installed (named)."""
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
        publishers[message.topic] = node.create_publisher(
            kind, message.topic, profile(recorded_qos(message.topic, message.qos)))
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
        start, messages = _messages(args)
    except RecordingError as error:
        print(f"needle-replay: {error}", file=sys.stderr)
        return 2
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = Node("needle_replay")
    stopping = stop_on_signals()
    try:
        publishers = _publishers(node, messages, args.file)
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
