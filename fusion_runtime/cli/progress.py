"""The live one-line status a mission shows on stderr: progress to the goal, phase, controllers."""

from __future__ import annotations

import sys

from fusion_runtime.records import CycleRecord, HealthSample
from fusion_runtime.waypoints import WaypointFollower

__all__ = ["LinkRateWarning", "ProgressLine", "RecoveryNote"]


class ProgressLine:
    """Callable mission listener that redraws one status line on stderr every ``every`` cycles.

    The first distance it is given (mm) is taken as the whole way, so the bar needs no route.
    With a ``route`` (a map mission) the distance is the one left along the route, the whole
    way is the route's length, and the line names the active waypoint (``wp 2/5 wp2``).
    It draws only on a terminal unless ``force`` is set.
    """

    def __init__(self, enabled: bool, every: int = 5, force: bool = False,
                 route: WaypointFollower | None = None) -> None:
        self.enabled = force or (enabled and sys.stderr.isatty())
        self.every = every
        self.route = route
        self.total_mm: float | None = route.length_mm if route is not None else None
        self.last = ""

    def __call__(self, rec: CycleRecord, dist_mm: float) -> None:
        if self.total_mm is None:
            self.total_mm = max(dist_mm, 1.0)
        if not self.enabled or rec.cycle % self.every:
            return
        frac = min(1.0, max(0.0, 1.0 - dist_mm / self.total_mm))
        bar = "#" * int(frac * 30)
        active = ",".join(c.name for c in rec.controllers if c.active)
        where = "to goal"
        if self.route is not None:
            r = self.route
            where = f"wp {r.index + 1}/{r.count} {r.name}  left"
        self.last = (f"\r[{bar:<30s}] {frac * 100:5.1f}%  t={rec.t:6.1f}s  "
                     f"{where} {dist_mm / 1000:5.2f} m  phase {rec.phase}  active {active:<28s}")
        sys.stderr.write(self.last)
        sys.stderr.flush()

    def done(self) -> None:
        """End the status line (a newline), if one was drawn."""
        if self.enabled and self.last:
            sys.stderr.write("\n")
            self.last = ""


class LinkRateWarning:
    """Mission listener: one warning on stderr when the link does not carry the SIP cycle.

    A serial line too slow for the SIPs and commands of a cycle (a low baud rate, a long radio
    link) shows as SIPs arriving less often than the robot sends them. After ``patience``
    health samples in a row (about one a second) below ``fraction`` of ``expected_hz`` it says
    so once, with the rate it sees; it never stops the mission.
    """

    def __init__(self, expected_hz: float = 10.0, fraction: float = 0.8, patience: int = 3) -> None:
        self.expected_hz = expected_hz
        self.fraction = fraction
        self.patience = patience
        self._low = 0
        self.warned = False

    def on_health(self, sample: HealthSample) -> None:
        if self.warned or sample.link != "connected" or sample.sip_rate_hz <= 0.0:
            self._low = 0
            return
        if sample.sip_rate_hz >= self.fraction * self.expected_hz:
            self._low = 0
            return
        self._low += 1
        if self._low >= self.patience:
            self.warned = True
            sys.stderr.write(
                f"\np2dx run: warning: the link carries {sample.sip_rate_hz:.1f} SIPs/s of the "
                f"{self.expected_hz:g} the robot sends; the serial speed (link.baud) or the link "
                "is too slow for the cycle, so commands act on old data\n")
            sys.stderr.flush()


class RecoveryNote:
    """Mission listener: one line on stderr for each no-progress recovery turn, so that a user
    watching the robot turn on the spot knows why (it shows within a health period)."""

    def __init__(self) -> None:
        self.said = 0

    def on_health(self, sample: HealthSample) -> None:
        if sample.recoveries <= self.said:
            return
        self.said = sample.recoveries
        sys.stderr.write(
            "\np2dx run: no progress toward the goal for loop.progress_window_s: turning on the "
            "spot to the open heading nearest the goal, then the fusion starts afresh "
            f"(recovery {self.said} of loop.progress_recoveries)\n")
        sys.stderr.flush()
