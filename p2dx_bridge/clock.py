"""The robot clock: one notion of mission time for a host talking to a Pioneer.

Against a real robot running in real time the wall clock is the robot's time. An emulator run
faster than real time, or in lockstep with its client, has a time of its own, and so does a
controller whose SIPs carry ``uC TIME`` (newer ARCOS firmware, and this project's emulator):
the controller's millisecond clock, which keeps counting through SIPs lost on the wire.

Modes:
- ``wall``: seconds of the host's monotonic clock since the clock started.
- ``robot``: seconds of the controller's uC TIME since the first SIP. SIPs without uC TIME
  (AMRISim, older firmware) advance it by one SIP cycle each; lost SIPs are then invisible.
- ``auto``: ``robot`` when the first SIP carries uC TIME, ``wall`` otherwise.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from p2dx_bridge.sip import Sip

__all__ = ["CLOCK_MODES", "RobotClock"]

CLOCK_MODES = ("auto", "wall", "robot")

_U32 = 1 << 32
_HALF_U32 = 1 << 31
# A uC TIME step larger than this (or backwards) is a controller restart, not elapsed time.
_MAX_STEP_MS = 60_000


class RobotClock:
    """Mission time (s) from SIPs; see the module docstring for the modes.

    ``on_sip`` is called for every decoded SIP and returns that SIP's time; ``sip_s`` is the
    time of the latest SIP, ``now()`` the time now (the latest SIP's in robot mode: between
    SIPs the robot's time is not known). ``sip_cycle_s`` is the controller's SIP period.
    """

    def __init__(self, mode: str = "auto", sip_cycle_s: float = 0.1,
                 wall: Callable[[], float] = time.monotonic) -> None:
        if mode not in CLOCK_MODES:
            raise ValueError(f"clock must be one of {', '.join(CLOCK_MODES)}, got {mode!r}")
        self.requested = mode
        self.sip_cycle_s = sip_cycle_s
        self._wall = wall
        self._wall0 = wall()
        self.mode: str | None = None if mode == "auto" else mode  # decided at the first SIP
        self.source = "wall clock" if mode == "wall" else ""
        self.sip_s = 0.0
        self._last_uc: int | None = None
        self._last_wall = self._wall0
        self.restarts = 0  # uC TIME went backwards or jumped: the controller restarted
        self.sips = 0

    def on_sip(self, sip: Sip) -> float:
        """Fold in one SIP; returns its time (s)."""
        wall = self._wall()
        if self.mode is None:
            self.mode = "robot" if sip.uc_time_ms is not None else "wall"
            self.source = "uC TIME" if self.mode == "robot" else "wall clock (SIPs carry no uC TIME)"
        if self.mode == "wall":
            self.sip_s = wall - self._wall0
        elif sip.uc_time_ms is None:
            if not self.source:
                self.source = "SIP count (SIPs carry no uC TIME: lost SIPs are not counted)"
            self.sip_s = self.sip_s + self.sip_cycle_s if self.sips else 0.0
        else:
            if not self.source:
                self.source = "uC TIME"
            self._advance_uc(sip.uc_time_ms, wall)
        self._last_wall = wall
        self.sips += 1
        return self.sip_s

    def _advance_uc(self, uc_ms: int, wall: float) -> None:
        last = self._last_uc
        self._last_uc = uc_ms
        if last is None:
            return  # the first SIP is time zero of the robot clock
        step = (uc_ms - last) % _U32
        if step >= _HALF_U32 or step > _MAX_STEP_MS:
            # The controller restarted (or a corrupt value slipped through): carry on from the
            # last known time plus the wall time that passed, and count it.
            self.restarts += 1
            self.sip_s += max(0.0, wall - self._last_wall)
            return
        self.sip_s += step / 1000.0

    def now(self) -> float:
        """The time now (s): the wall clock's in wall mode, the latest SIP's otherwise."""
        if self.mode == "wall" or self.mode is None:
            return self._wall() - self._wall0
        return self.sip_s

    def describe(self) -> str:
        """One line for users: which clock runs the mission and where it comes from."""
        if self.mode is None:
            return f"{self.requested} (no SIP yet)"
        origin = "requested" if self.requested == self.mode else f"{self.requested} chose it"
        return f"{self.mode}: {self.source} ({origin})"
