"""Mission watchdogs: motors off, wheels stalled, no progress, and the mission time limit.

The control loop feeds one :class:`Safety` per mission with every SIP (time ``t`` in s on the
loop's clock: simulated seconds in lockstep, wall seconds otherwise; distances in mm, speeds in
mm/s). Each call returns a :class:`Verdict`: go on with the fusion, hold still, back off, or end
the mission with a named outcome. Nothing here does I/O except through the ``enable`` callback
(which sends ENABLE 1). Every outcome has one exit code in :data:`OUTCOMES`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from fusion_runtime.config import Config

__all__ = ["OUTCOMES", "exit_code", "mission_timeout_s", "Verdict", "Safety", "SafetyReport"]

#: outcome -> (exit code of `p2dx run`, what it means)
OUTCOMES: dict[str, tuple[int, str]] = {
    "goal": (0, "goal reached within loop.goal_tolerance_mm"),
    "link_lost": (1, "no SIP for link.sip_timeout_s, a reset notice, or the port failed"),
    "timeout": (1, "mission time limit (--timeout / loop.max_duration_s, or derived) passed"),
    "stopped": (1, "a stop input (Zenoh p2dx/<robot>/stop) ended the mission"),
    "motors_disabled": (1, "motors off and ENABLE did not bring them back (--on-motors-off stop)"),
    "stalled": (1, "wheels stalled while driving forward (--on-stall stop, or backoffs used up)"),
    "no_progress": (1, "distance to goal not reduced by loop.progress_min_mm in progress_window_s"
                       " (after loop.progress_recoveries recovery turns)"),
    "unreachable": (1, "the sonar grid leaves no route to the goal wide enough for the body"
                       " (loop.replans); the robot was stopped"),
    "interrupted": (130, "Ctrl-C or SIGTERM; the robot was stopped"),
}


def exit_code(outcome: str) -> int:
    """The exit code of ``outcome`` (1 for anything unknown)."""
    return OUTCOMES.get(outcome, (1, ""))[0]


def mission_timeout_s(cfg: Config, start_xy_mm: tuple[float, float],
                      goal_xy_mm: tuple[float, float], route_mm: float | None = None) -> float:
    """``loop.max_duration_s`` if set, else max(``timeout_min_s``, ``timeout_factor`` x the
    distance start -> goal / ``controllers.v_max_mm_s``), in s. The distance is the route's
    length ``route_mm`` when there is a route, else the straight line."""
    loop = cfg.loop
    if loop.max_duration_s is not None:
        return float(loop.max_duration_s)
    dist = (route_mm if route_mm is not None
            else math.hypot(goal_xy_mm[0] - start_xy_mm[0], goal_xy_mm[1] - start_xy_mm[1]))
    return max(loop.timeout_min_s, loop.timeout_factor * dist / cfg.controllers.v_max_mm_s)


@dataclass(frozen=True, slots=True)
class Verdict:
    """What the loop does this cycle.

    ``drive``: run the fusion; ``hold``: send VEL 0 / RVEL 0 (no fusion step); ``backoff``:
    send (``vel_mm_s``, 0); ``recover``: no progress for a window, and a recovery is left (the
    loop turns to the open heading nearest the goal, or ends ``no_progress`` if none is clear); ``end``: stop
    with ``outcome`` and ``message``."""

    action: Literal["drive", "hold", "backoff", "recover", "end"]
    outcome: str = ""
    message: str = ""
    vel_mm_s: float = 0.0
    note: str = ""


_DRIVE = Verdict("drive")


@dataclass(slots=True)
class SafetyReport:
    """Totals for the run folder and health (times in s, distances in mm)."""

    motors: str = "on"  # "on" | "off" (re-enabling) | "waiting" (on_motors_off = wait)
    motors_off_events: int = 0
    motors_wait_s: float = 0.0  # time with the motors off while the mission wanted motion
    enables_sent: int = 0
    stalls: int = 0  # stall detections (each ends the mission or starts a backoff)
    backoffs: int = 0
    backoff_s: float = 0.0
    recoveries: int = 0  # no-progress windows answered with a recovery turn
    retraces: int = 0  # times the robot backed out along the way it came (retrace.py)
    turn_guards: int = 0  # commands the loop's turn guard changed (fused or route turns)
    envelope_limits: int = 0  # fused commands the map envelope eased (map missions)
    replans: int = 0  # no-progress windows answered with a route on the sonar grid
    reanchors: int = 0  # reconnects after which the echoes moved the pose (docs/mapping.md)
    timeout_s: float = 0.0
    progress_best_mm: float = math.inf
    events: list[dict[str, object]] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping (events last)."""
        best = self.progress_best_mm
        return {
            "motors": self.motors, "motors_off_events": self.motors_off_events,
            "motors_wait_s": round(self.motors_wait_s, 3), "enables_sent": self.enables_sent,
            "stalls": self.stalls, "backoffs": self.backoffs,
            "backoff_s": round(self.backoff_s, 3), "recoveries": self.recoveries,
            "retraces": self.retraces,
            "turn_guards": self.turn_guards, "envelope_limits": self.envelope_limits,
            "replans": self.replans,
            "reanchors": self.reanchors,
            "timeout_s": round(self.timeout_s, 3),
            "progress_best_mm": None if not math.isfinite(best) else round(best, 1),
            "events": list(self.events),
        }


class Safety:
    """The watchdogs of one mission.

    ``enable``: sends ENABLE 1 (None: never re-enable, e.g. link.enable_motors = false).
    ``timeout_s``: the mission time limit (see :func:`mission_timeout_s`).
    """

    def __init__(self, cfg: Config, timeout_s: float,
                 enable: Callable[[], None] | None = None) -> None:
        self.loop = cfg.loop
        self.timeout_s = timeout_s
        self._enable = enable
        self.report = SafetyReport(timeout_s=timeout_s)
        self._t_prev: float | None = None
        # motors
        self._off_since: float | None = None
        self._enables = 0
        self._last_enable = -math.inf
        # stall / backoff
        self._stall_since: float | None = None
        self._backoff_from: tuple[float, float] | None = None
        self._backoff_t0 = 0.0
        # progress
        self._anchor_err: float | None = None
        self._anchor_t = 0.0
        self._stall_seen_t = -math.inf  # the last SIP with a stall bit set (s)

    # ---------------------------------------------------------------- the cycle
    def check(self, t: float, x_mm: float, y_mm: float, err_mm: float, motors_on: bool,
              stalled: bool, commanded_vel_mm_s: float) -> Verdict:
        """One SIP: pose (mm, world frame), distance to goal (mm), motors flag, stall bits,
        the VEL sent last cycle (mm/s). Returns the verdict for this cycle."""
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        if self._anchor_err is None:
            self._anchor_err, self._anchor_t = err_mm, t
        self.report.progress_best_mm = min(self.report.progress_best_mm, err_mm)
        if stalled:
            self._stall_seen_t = t
        if t > self.timeout_s:
            return Verdict("end", "timeout", f"goal not reached in {self.timeout_s:g} s")
        v = self._motors(t, dt, motors_on)
        if v is not None:
            self._anchor_t += dt  # waiting for the motors is not a lack of progress
            self._stall_since = None
            return v
        v = self._stall(t, dt, x_mm, y_mm, stalled, commanded_vel_mm_s)
        if v is not None:
            if v.action == "backoff":
                self._anchor_t += dt
            return v
        return self._progress(t, err_mm)

    # ------------------------------------------------------------------ motors
    def _motors(self, t: float, dt: float, on: bool) -> Verdict | None:
        rep = self.report
        loop = self.loop
        if on:
            if self._off_since is not None:
                rep.events.append({"t": round(t, 3), "event": "motors_on",
                                   "off_s": round(t - self._off_since, 3)})
            self._off_since = None
            self._enables = 0
            rep.motors = "on"
            return None
        if self._off_since is None:
            self._off_since = t
            self._last_enable = -math.inf
            rep.motors_off_events += 1
            rep.events.append({"t": round(t, 3), "event": "motors_off"})
        else:
            rep.motors_wait_s += dt
        can_enable = self._enable is not None and self._enables < loop.motors_enable_retries
        if can_enable and t - self._last_enable >= loop.motors_enable_interval_s:
            assert self._enable is not None
            self._enable()
            self._enables += 1
            self._last_enable = t
            rep.enables_sent += 1
        if can_enable or t - self._last_enable < loop.motors_enable_interval_s:
            rep.motors = "off"
            return Verdict("hold", note="motors off: ENABLE sent")
        if loop.on_motors_off == "wait":
            if rep.motors != "waiting":
                rep.events.append({"t": round(t, 3), "event": "motors_wait"})
            rep.motors = "waiting"
            return Verdict("hold", note="motors off: waiting")
        rep.motors = "off"
        sent = self._enables
        return Verdict("end", "motors_disabled",
                       f"motors are off and stayed off after {sent} ENABLE command"
                       f"{'' if sent == 1 else 's'}: check the MOTORS button, the e-stop and "
                       "the battery (--on-motors-off wait holds until they are back)")

    # ------------------------------------------------------------------- stall
    def _stall(self, t: float, dt: float, x: float, y: float, stalled: bool,
               vel: float) -> Verdict | None:
        loop = self.loop
        rep = self.report
        if self._backoff_from is not None:
            gone = math.hypot(x - self._backoff_from[0], y - self._backoff_from[1])
            limit = 2.0 * loop.backoff_distance_mm / loop.backoff_speed_mm_s + 1.0
            rep.backoff_s += dt
            if gone < loop.backoff_distance_mm and t - self._backoff_t0 < limit:
                return Verdict("backoff", vel_mm_s=-loop.backoff_speed_mm_s,
                               note=f"stalled: backing off ({gone:.0f} mm)")
            self._backoff_from = None
            self._stall_since = None
            rep.events.append({"t": round(t, 3), "event": "backoff_done",
                               "distance_mm": round(gone, 1)})
            return Verdict("drive", note="backoff done")
        if not (stalled and vel >= loop.stall_min_vel_mm_s):
            self._stall_since = None
            return None
        if self._stall_since is None:
            self._stall_since = t
        if t - self._stall_since < loop.stall_time_s:
            return None
        rep.stalls += 1
        rep.events.append({"t": round(t, 3), "event": "stalled"})
        if loop.on_stall == "backoff" and rep.backoffs < loop.backoff_max:
            rep.backoffs += 1
            self._backoff_from = (x, y)
            self._backoff_t0 = t
            return Verdict("backoff", vel_mm_s=-loop.backoff_speed_mm_s,
                           note="stalled: backing off")
        why = (f"after {rep.backoffs} backoffs" if loop.on_stall == "backoff"
               else "(--on-stall backoff reverses and retries)")
        return Verdict("end", "stalled",
                       f"wheels stalled for {loop.stall_time_s:g} s while driving forward {why}")

    def back_off(self, t: float, x_mm: float, y_mm: float, why: str) -> Verdict:
        """Start reversing ``loop.backoff_distance_mm`` from (x, y) mm now (``t`` s): the
        no-progress recovery's answer when no turn is clear. The checks that follow carry it
        on and end it with a ``drive`` verdict noted "backoff done"."""
        self.report.backoffs += 1
        self._backoff_from = (x_mm, y_mm)
        self._backoff_t0 = t
        self.report.events.append({"t": round(t, 3), "event": "backoff", "why": why})
        return Verdict("backoff", vel_mm_s=-self.loop.backoff_speed_mm_s, note=why)

    # ---------------------------------------------------------------- progress
    @property
    def progress_since_s(self) -> float:
        """Mission time (s) the progress window runs from: when the distance to the goal last
        fell by ``loop.progress_min_mm``, or a window or a new route last started it."""
        return self._anchor_t

    def replanned(self, t: float, err_mm: float) -> None:
        """The loop answered the last recovery with a new route: the progress window starts
        again from the route's length ``err_mm`` (mm), and the recovery is given back, so the
        turn on the spot is still there if the route does not help."""
        self._anchor_err, self._anchor_t = err_mm, t
        self.report.recoveries = max(0, self.report.recoveries - 1)
        self.report.replans += 1
        self.report.events.append({"t": round(t, 3), "event": "replanned",
                                   "route_mm": round(err_mm, 1)})

    def rerouted(self, t: float, err_mm: float) -> None:
        """The loop took a new route because the old one ran into something the sonar
        found: progress now counts from the new route's length ``err_mm`` (mm), and the
        window goes on (a robot that keeps being rerouted without getting nearer still meets
        the watchdog)."""
        self._anchor_err = err_mm
        self.report.replans += 1
        self.report.events.append({"t": round(t, 3), "event": "rerouted",
                                   "route_mm": round(err_mm, 1)})

    def reanchored(self, t: float, dx_mm: float, dy_mm: float, dth_rad: float,
                   gain: float) -> None:
        """After a reconnect the echoes moved the pose by (dx, dy) mm and dth rad; ``gain``:
        how much better that explains them than no move (nats)."""
        self.report.reanchors += 1
        self.report.events.append({"t": round(t, 3), "event": "reanchored",
                                   "dx_mm": round(dx_mm, 1), "dy_mm": round(dy_mm, 1),
                                   "dth_deg": round(math.degrees(dth_rad), 2),
                                   "gain": round(gain, 1)})

    def _progress(self, t: float, err: float) -> Verdict:
        loop = self.loop
        assert self._anchor_err is not None
        if err <= self._anchor_err - loop.progress_min_mm:
            self._anchor_err, self._anchor_t = err, t
        elif t - self._anchor_t >= loop.progress_window_s:
            # Stall bits within the window mean the body has been pushing against something
            # the sonar may not see (below its plane, between beams): a turn planned from the
            # sonar is not to be trusted there, and ending is the safe answer.
            touched = t - self._stall_seen_t <= loop.progress_window_s
            left = self.report.recoveries < loop.progress_recoveries
            if left and not touched:
                # one more window, after the loop's recovery turn
                self.report.recoveries += 1
                self._anchor_err, self._anchor_t = err, t
                self.report.events.append({"t": round(t, 3), "event": "no_progress_recovery",
                                           "distance_mm": round(err, 1)})
                return Verdict("recover", note="no progress: recovery turn")
            return Verdict("end", "no_progress",
                           f"distance to goal {err / 1000:.2f} m did not fall by "
                           f"{loop.progress_min_mm / 1000:g} m in {loop.progress_window_s:g} s"
                           + ("; the wheels stalled in that time, so no recovery turn"
                              if left and touched else ""))
        return _DRIVE
