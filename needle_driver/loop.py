"""Loops on threads of their own: the base (`Worker`), the driver's command loop on absolute
deadlines (`CommandLoop`), and the inbox that checks plans beside it (`Inbox`)."""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field


class Worker:
    """Subclasses implement `_run`, which loops while `self._running` is set."""

    thread_name = "worker"

    def __init__(self) -> None:
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self):
        self._running.set()
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        raise NotImplementedError


@dataclass
class LoopStats:
    periods: int = 0
    missed: int = 0
    periods_s: list[float] = field(default_factory=list)


class CommandLoop(Worker):
    """Runs `driver.tick` every 1/command_rate_hz on its own thread, on absolute deadlines (a
    driver.Driver, or anything with `tick(dt)` and `config.command_rate_hz`)."""

    thread_name = "command-loop"

    def __init__(self, driver, record_periods: bool = False, freeze_gc: bool = True) -> None:
        super().__init__()
        self.driver = driver
        self.stats = LoopStats()
        self.record_periods = record_periods
        self.freeze_gc = freeze_gc

    def start(self):
        """Start the loop; with `freeze_gc`, everything that exists by then (the node, its
        libraries, the calibration, the DBC) is moved out of the garbage collector's sight
        (gc.freeze), so that a full collection, which runs on whichever thread allocates, no
        longer walks it: its pause in a tick stays small."""
        if self.freeze_gc:
            gc.collect()
            gc.freeze()
        return super().start()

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


class Inbox(Worker):
    """Hands items to `handle` on a thread of its own, one at a time, so whoever puts them (a ROS
    callback) never waits for the handling. Newest first: an item that arrives while another
    still waits replaces it, and `superseded(dropped, newer)` says so."""

    thread_name = "inbox"

    def __init__(self, handle: Callable, superseded: Callable) -> None:
        super().__init__()
        self._handle, self._superseded = handle, superseded
        self._pending = None
        self._ready = threading.Condition()

    def put(self, item) -> None:
        with self._ready:
            dropped, self._pending = self._pending, item
            self._ready.notify()
        if dropped is not None:
            self._superseded(dropped, item)

    def stop(self) -> None:
        self._running.clear()
        with self._ready:
            self._ready.notify()
        super().stop()

    def _run(self) -> None:
        while True:
            with self._ready:
                while self._pending is None and self._running.is_set():
                    self._ready.wait()
                if not self._running.is_set():
                    return
                item, self._pending = self._pending, None
            self._handle(item)
