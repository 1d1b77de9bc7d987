"""A loop on a daemon thread between start() and stop(): the command loop and the simulator."""

from __future__ import annotations

import threading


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
