"""The live one-line status a mission shows on stderr: progress to the goal, phase, controllers."""

from __future__ import annotations

import sys

from fusion_runtime.records import CycleRecord

__all__ = ["ProgressLine"]


class ProgressLine:
    """Callable mission listener that redraws one status line on stderr every ``every`` cycles.

    The first distance it is given (mm) is taken as the whole way, so the bar needs no route.
    It draws only on a terminal unless ``force`` is set.
    """

    def __init__(self, enabled: bool, every: int = 5, force: bool = False) -> None:
        self.enabled = force or (enabled and sys.stderr.isatty())
        self.every = every
        self.total_mm: float | None = None
        self.last = ""

    def __call__(self, rec: CycleRecord, dist_mm: float) -> None:
        if self.total_mm is None:
            self.total_mm = max(dist_mm, 1.0)
        if not self.enabled or rec.cycle % self.every:
            return
        frac = min(1.0, max(0.0, 1.0 - dist_mm / self.total_mm))
        bar = "#" * int(frac * 30)
        active = ",".join(c.name for c in rec.controllers if c.active)
        self.last = (f"\r[{bar:<30s}] {frac * 100:5.1f}%  t={rec.t:6.1f}s  "
                     f"to goal {dist_mm / 1000:5.2f} m  phase {rec.phase}  active {active:<28s}")
        sys.stderr.write(self.last)
        sys.stderr.flush()

    def done(self) -> None:
        """End the status line (a newline), if one was drawn."""
        if self.enabled and self.last:
            sys.stderr.write("\n")
            self.last = ""
