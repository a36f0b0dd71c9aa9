"""A progress bar for batches of work on stderr: items done / total, rate and time left.

On a terminal it redraws one line in place; on anything else (a log file, a CI pipe) it writes a
plain line now and then, so a log is not flooded with carriage returns.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressBar", "format_duration"]


def format_duration(seconds: float) -> str:
    """``H:MM:SS`` (or ``M:SS`` under an hour) for a duration in seconds; ``?`` if unknown."""
    if seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Counts ``total`` items of ``unit`` as they finish and shows done/total, rate and ETA.

    ``update(done)`` is called with the number finished so far. On a terminal (or ``tty=True``)
    the line is redrawn at most every ``redraw_s`` seconds; otherwise a line is written at most
    every ``every_s`` seconds. The first and the last state are always shown. ``clock`` is a
    monotonic clock in seconds (a parameter so the bar can be tested without waiting).
    """

    def __init__(self, total: int, unit: str = "missions", stream: TextIO | None = None,
                 tty: bool | None = None, every_s: float = 10.0, redraw_s: float = 0.1,
                 width: int = 30, clock: Callable[[], float] = time.monotonic) -> None:
        self.total = total
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.min_gap_s = redraw_s if self.tty else every_s
        self.width = width
        self.clock = clock
        self.t0 = clock()
        self.done = 0
        self._shown_at: float | None = None
        self._drawn = False

    def line(self) -> str:
        """The current state as text, without line ending."""
        elapsed = self.clock() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        fill = int(self.width * frac)
        bar = "#" * fill + "-" * (self.width - fill)
        return (f"[{bar}] {self.done}/{self.total} {self.unit}  {rate:.2f}/s  "
                f"elapsed {format_duration(elapsed)}  ETA "
                f"{format_duration(0.0 if self.done >= self.total else left)}")

    def update(self, done: int) -> None:
        """Record ``done`` items finished; show the state if it is due (always at the end)."""
        self.done = done
        now = self.clock()
        last = done >= self.total
        if not last and self._shown_at is not None and now - self._shown_at < self.min_gap_s:
            return
        self._shown_at = now
        if self.tty:
            self.stream.write("\r" + self.line())
            self._drawn = True
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the terminal line (a newline) if one was drawn."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
