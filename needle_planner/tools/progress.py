"""A progress bar for the command-line tools: one line updated in place on a terminal; elsewhere
(a log, a pipe) a line at each quarter of the way and whenever its state changes."""

from __future__ import annotations

import sys


class ProgressBar:
    WIDTH = 30

    def __init__(self, label: str, stream=sys.stdout) -> None:
        self.label = label
        self.stream = stream
        self.tty = stream.isatty()
        self.last_quarter = -1
        self.last_state: object = None
        self.shown = False

    def show(self, progress: float, text: str, state: object = None) -> None:
        """The bar at `progress` (0..1) followed by `text`; `state` is what a change of which
        prints a new line off a terminal."""
        progress = min(max(progress, 0.0), 1.0)
        filled = int(progress * self.WIDTH)
        line = f"{self.label} [{'#' * filled}{'-' * (self.WIDTH - filled)}] {progress:4.0%}  {text}"
        if self.tty:
            self.stream.write("\r" + line.ljust(90))
        else:
            quarter = int(progress * 4)
            if quarter == self.last_quarter and state == self.last_state:
                return
            self.last_quarter = quarter
            self.stream.write(line + "\n")
        self.last_state = state
        self.shown = True
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()
        self.shown = False
