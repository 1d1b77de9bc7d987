"""Spinning a node until SIGINT or SIGTERM (ROS adapter layer).

rclpy's own SIGINT handler raises KeyboardInterrupt wherever the main thread is. Inside one of
rclpy's C++ calls (taking a message off a busy topic) that surfaces as a RuntimeError, and the
process dies with a traceback instead of shutting down. These handlers only take note, and the
spin loop stops between callbacks.
"""

from __future__ import annotations

import signal

import rclpy


def stop_on_signals() -> list[int]:
    """Install SIGINT and SIGTERM handlers (after rclpy.init) that append the signal to the
    list returned: it is non-empty once the process was asked to stop."""
    stopping: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stopping.append(signum))
    return stopping


def spin_until_stopped(node, period: float = 0.1) -> None:
    """Run the node's callbacks until SIGINT, SIGTERM or the context's shutdown."""
    stopping = stop_on_signals()
    while not stopping and rclpy.ok():
        rclpy.spin_once(node, timeout_sec=period)
