"""SIGINT and SIGTERM (ros.spin): noted between callbacks; inside interruptible work (a
planner's search) they stop it at once."""

import os
import signal
import threading
import time

import pytest

from needle_planner.ros.spin import Stopping, interruptible, stop_on_signals


@pytest.fixture
def handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield stop_on_signals()
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_a_signal_stops_interruptible_work_at_once(handlers):
    timer = threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    with pytest.raises(Stopping), interruptible():
        deadline = time.monotonic() + 60  # a search that would run a minute
        while time.monotonic() < deadline:
            pass
    timer.join()
    assert time.monotonic() < deadline and handlers == [signal.SIGTERM]


def test_outside_interruptible_work_a_signal_is_only_noted(handlers):
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0)  # the handler runs in this thread between two bytecodes
    assert handlers == [signal.SIGINT]
