"""The map envelope: a fused command checked against the map's solids before it goes out.

On a map mission the fusion steers by the sonar and the route, but the map knows every wall
to the millimetre. Each cycle :meth:`MapEnvelope.limit` follows the body's rectangle from the
pose and speeds of the SIP along the way the command would take it: the command kept for
``commit_s`` and then a stop, the speeds ramped at the controller's rates
(:func:`brake_path`), and takes its least distance to the map's solids on the way
(``World.box_clearance``). A command whose way keeps ``margin_mm``, or that does not bring the
body nearer than it is now where it is already nearer than that, goes out as it is. Otherwise
the nearest command that does goes out (:func:`_candidates`: the speed scaled down, the turn
eased or another, then turns on the spot), or a stop. A standstill it keeps up for a second is
released for two, so that it never holds the fusion for good: then only a way within
``_RELEASED_MM`` of the map is refused, and a command that even that holds is a stop. The
paper's law is not touched: the envelope only bounds what leaves the loop, as Nav2's collision
monitor bounds a controller's output.

Where the route itself leaves the body less than the margin (a passage 740 mm wide leaves the
425 mm body 156 mm a side at best), no command could keep it, and the envelope would hold the
robot at the door until its release let the fusion through blind. So after :meth:`follow` the
margin near the robot is what the route keeps within ``_ROUTE_NEAR_MM`` of it (the body placed
along each leg on its heading, less ``_ROUTE_SLACK_MM``), never more than ``margin_mm`` and
never less than ``_ROUTE_FLOOR_MM``.

The check is in the map frame, so it is as good as the pose: dead reckoning's drift eats into
the margin. Echoes of what the map lacks are the turn guard's (recovery.py), which the loop
asks again about a command the envelope changed, and the sonar grid's (mapping/).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from p2dx_maps.route_fit import BodyBox, Solids, body_along, turn_clearance

__all__ = ["BodyBox", "Dynamics", "MapEnvelope", "arc_pose", "brake_path", "map_envelope"]

#: the speed scales and the turns (deg/s) of the commands tried when the fused one comes too
#: near, nearest first (:func:`_candidates`); turning on the spot and stopping come last
_SPEEDS = (1.0, 0.6, 0.3)
_TURNS = tuple(float(w) for w in range(-90, 91, 15))
#: mm: the margin while a standstill is released: about contact, with room for the pose's
#: error (a release that let through what came within 1 mm touched a wall with 7 mm of it)
_RELEASED_MM = 20.0
#: mm/s: a bounded command slower than this holds the robot where it is
_MOVING_MM_S = 30.0
#: mm: the route within this of the axle bounds the margin there (the body's length, and a
#: little more, so that the margin is thinned before the body enters a narrow stretch)
_ROUTE_NEAR_MM = 600.0
#: mm: the margin kept below what the route keeps: the robot is never exactly on it
_ROUTE_SLACK_MM = 15.0
#: mm: the least margin a route can bring the envelope down to
_ROUTE_FLOOR_MM = 60.0
#: mm: spacing of the body's placements along the route for its profile
_ROUTE_STEP_MM = 50.0


@dataclass(frozen=True, slots=True)
class Dynamics:
    """The robot's speed-up and slow-down rates (mm/s^2, deg/s^2; ARCOS's defaults)."""

    accel_mm_s2: float = 300.0
    decel_mm_s2: float = 300.0
    rot_accel_deg_s2: float = 100.0
    rot_decel_deg_s2: float = 100.0


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """One step of a rate-limited speed: ``accel`` while speeding up the same way, else
    ``decel`` (units per s^2, ``dt`` s)."""
    up = current * target >= 0.0 and abs(target) > abs(current)
    step = (accel if up else decel) * dt
    return target if abs(target - current) <= step else current + math.copysign(step,
                                                                                 target - current)


def brake_path(x: float, y: float, th: float, now: tuple[float, float],
               command: tuple[float, float], dyn: Dynamics, commit_s: float,
               step_s: float) -> list[tuple[float, float, float]]:
    """The poses (mm, mm, rad), one each ``step_s``, of a robot at (x, y, th) moving at
    ``now`` (mm/s, deg/s) that is sent ``command`` for ``commit_s`` and then a stop, its
    speeds ramped at ``dyn``'s rates."""
    v, w = now
    poses: list[tuple[float, float, float]] = []
    commit = round(commit_s / step_s)
    target = command
    k = 0
    while True:
        if k >= commit:
            if v == 0.0 and w == 0.0:
                return poses
            target = (0.0, 0.0)
        v = _ramp(v, target[0], dyn.accel_mm_s2, dyn.decel_mm_s2, step_s)
        w = _ramp(w, target[1], dyn.rot_accel_deg_s2, dyn.rot_decel_deg_s2, step_s)
        x, y, th = arc_pose(x, y, th, v, math.radians(w), step_s)
        poses.append((x, y, th))
        k += 1


def arc_pose(x: float, y: float, th: float, v_mm_s: float, w_rad_s: float,
             t_s: float) -> tuple[float, float, float]:
    """The pose (mm, mm, rad) after ``t_s`` s on the arc of constant ``v_mm_s`` and
    ``w_rad_s`` from (x, y, th)."""
    if abs(w_rad_s) < 1e-9:
        return x + v_mm_s * t_s * math.cos(th), y + v_mm_s * t_s * math.sin(th), th
    r = v_mm_s / w_rad_s
    th1 = th + w_rad_s * t_s
    return x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), th1


class MapEnvelope:
    """Bounds fused commands by the body's clearance from ``solids`` (a map's World).

    ``margin_mm`` > 0: the clearance a command's path must keep; ``commit_s``: how long (s) a
    command is followed before the path brakes (:func:`brake_path`); ``step_s``: how often (s)
    along the path the body is placed; ``tolerance_mm``: how much nearer than now a path may
    bring a body already inside the margin.
    """

    __slots__ = ("solids", "margin_mm", "commit_s", "step_s", "tolerance_mm",
                 "hold_s", "yield_s", "_held_since", "_yield_until", "_route", "_profile")

    def __init__(self, solids: Solids, margin_mm: float, commit_s: float = 0.8,
                 step_s: float = 0.1, tolerance_mm: float = 0.5) -> None:
        if margin_mm <= 0 or commit_s < 0 or step_s <= 0:
            raise ValueError("need margin_mm > 0, commit_s >= 0 and step_s > 0")
        self.solids = solids
        self.margin_mm = float(margin_mm)
        self.commit_s = float(commit_s)
        self.step_s = float(step_s)
        self.tolerance_mm = float(tolerance_mm)
        # a standstill the envelope keeps up: after hold_s of it, for yield_s (robot s), it
        # refuses only a way into contact, and lets through a fused command that even that
        # would hold, so that it never traps the fusion where it stands
        self.hold_s = 1.0
        self.yield_s = 2.0
        self._held_since: float | None = None
        self._yield_until = -math.inf
        self._route: Sequence[Sequence[float]] | None = None
        self._profile: NDArray[np.float64] | None = None  # body_along's (K, 4)

    def follow(self, points: Sequence[Sequence[float]] | None) -> None:
        """The route the robot follows now (waypoints in mm, start first; None: none), whose
        own clearance bounds the margin near it (:meth:`margin_at`). The same object again
        costs nothing."""
        if points is not self._route:
            self._route = points
            self._profile = None

    def margin_at(self, x: float, y: float, body: BodyBox) -> float:
        """The margin (mm) kept at (x, y) mm: ``margin_mm``, or what the route followed keeps
        within ``_ROUTE_NEAR_MM`` less ``_ROUTE_SLACK_MM`` where that is less (never below
        ``_ROUTE_FLOOR_MM``)."""
        if self._route is None or len(self._route) < 2:
            return self.margin_mm
        if self._profile is None:
            self._profile = body_along(self._route, self.solids, body, _ROUTE_STEP_MM,
                                       self.margin_mm + _ROUTE_SLACK_MM)
        prof = self._profile
        near = prof[np.hypot(prof[:, 0] - x, prof[:, 1] - y) < _ROUTE_NEAR_MM, 2]
        if near.size == 0:
            return self.margin_mm
        keeps = float(near.min()) - _ROUTE_SLACK_MM
        return min(self.margin_mm, max(_ROUTE_FLOOR_MM, keeps))

    def clearance(self, x: float, y: float, th: float, body: BodyBox) -> float:
        """The body's least distance (mm) to the solids at pose (x, y mm, th rad); ``inf``
        beyond twice the margin."""
        return self.solids.box_clearance(x, y, th, body.front_mm, body.rear_mm,
                                         body.half_width_mm, 2.0 * self.margin_mm)

    def path_clearance(self, x: float, y: float, th: float, now: tuple[float, float],
                       command: tuple[float, float], dyn: Dynamics, body: BodyBox,
                       floor_mm: float) -> float:
        """Least clearance (mm) of the body on the way from pose (x, y mm, th rad) moving at
        ``now`` (mm/s, deg/s): toward ``command`` for ``commit_s``, then braking to a stop,
        both at the rates of ``dyn``; stops early once below ``floor_mm``."""
        least = math.inf
        for px, py, pth in brake_path(x, y, th, now, command, dyn, self.commit_s, self.step_s):
            least = min(least, self.clearance(px, py, pth, body))
            if least < floor_mm:
                break
        return least

    def turn_keeps(self, x: float, y: float, th: float, turn_rad: float, body: BodyBox) -> bool:
        """Whether turning on the spot from pose (x, y mm, th rad) through ``turn_rad`` (CCW
        positive) keeps the body the margin from the solids, or no nearer than it is now."""
        need = min(self.margin_at(x, y, body), self.clearance(x, y, th, body) - self.tolerance_mm)
        return turn_clearance(self.solids, body, x, y, th, turn_rad, 2.0 * self.margin_mm,
                              floor_mm=need) >= need

    def limit(self, x: float, y: float, th: float, v_mm_s: float, w_deg_s: float,
              body: BodyBox, now: tuple[float, float] = (0.0, 0.0),
              dyn: Dynamics | None = None, t_s: float = 0.0) -> tuple[float, float, str | None]:
        """The command (mm/s, deg/s) to send for the fused (``v_mm_s``, ``w_deg_s``) at map
        pose (x, y mm, th rad) while the robot moves at ``now`` (mm/s, deg/s), and a note when
        it was changed. ``dyn``: the robot's rates (default ARCOS's 300 mm/s^2, 100 deg/s^2)."""
        rates = dyn or Dynamics()
        if v_mm_s == 0.0 and w_deg_s == 0.0:
            return v_mm_s, w_deg_s, None
        if t_s >= self._yield_until:
            v, w, note = self._bounded(x, y, th, v_mm_s, w_deg_s, body, now, rates,
                                       self.margin_at(x, y, body))
            if note is None or abs(v) >= _MOVING_MM_S:
                self._held_since = None
                return v, w, note
            if self._held_since is None:
                self._held_since = t_s
            if t_s - self._held_since < self.hold_s:
                return v, w, note
            self._held_since = None
            self._yield_until = t_s + self.yield_s
        # released: only a way into (near) contact is refused; what even that holds stops
        v, w, note = self._bounded(x, y, th, v_mm_s, w_deg_s, body, now, rates,
                                   _RELEASED_MM)
        return v, w, note if note is None else note + " (released)"

    def _bounded(self, x: float, y: float, th: float, v_mm_s: float, w_deg_s: float,
                 body: BodyBox, now: tuple[float, float], rates: Dynamics,
                 margin_mm: float) -> tuple[float, float, str | None]:
        """:meth:`limit` with ``margin_mm`` (mm), without the standstill's release."""
        now_mm = self.clearance(x, y, th, body)
        need = min(margin_mm, now_mm - self.tolerance_mm)
        if now_mm > margin_mm + _reach_mm(now, (v_mm_s, w_deg_s), rates, self, body):
            return v_mm_s, w_deg_s, None  # nothing the way to a stop can reach is that near

        def keeps(v: float, w: float) -> bool:
            return self.path_clearance(x, y, th, now, (v, w), rates, body, need) >= need

        if keeps(v_mm_s, w_deg_s):
            return v_mm_s, w_deg_s, None
        for v, w in _candidates(v_mm_s, w_deg_s):
            if keeps(v, w):
                return v, w, f"envelope: {v:.0f} mm/s, {w:.0f} deg/s"
        return 0.0, 0.0, "envelope: stop"


def _candidates(v_mm_s: float, w_deg_s: float) -> list[tuple[float, float]]:
    """The commands near (``v_mm_s``, ``w_deg_s``) to try, nearest first: the speed as fused
    or scaled down (``_SPEEDS``) with the turn as fused, halved or one of ``_TURNS``, then
    those turns on the spot."""
    turns = {w_deg_s, 0.5 * w_deg_s, *_TURNS}
    moving = [(v_mm_s * sv, w) for sv in _SPEEDS for w in turns] if v_mm_s > 0.0 else []
    spots = [(0.0, w) for w in turns if w != 0.0]
    cands = [c for c in moving if c != (v_mm_s, w_deg_s)]
    cands.sort(key=lambda c: abs(c[0] - v_mm_s) / 300.0 + abs(c[1] - w_deg_s) / 90.0)
    spots.sort(key=lambda c: abs(c[1] - w_deg_s))
    return cands + spots


def _reach_mm(now: tuple[float, float], command: tuple[float, float], dyn: Dynamics,
              env: MapEnvelope, body: BodyBox) -> float:
    """A bound (mm) on how far any point of the body gets on :func:`brake_path`."""
    v = max(abs(now[0]), abs(command[0]))
    w = math.radians(max(abs(now[1]), abs(command[1])))
    t = env.commit_s + max(v / dyn.decel_mm_s2, math.degrees(w) / dyn.rot_decel_deg_s2)
    reach = math.hypot(max(body.front_mm, body.rear_mm), body.half_width_mm)
    return v * t + reach * min(math.pi, w * t)


def map_envelope(cfg: Any, solids: Solids | None) -> MapEnvelope | None:
    """The envelope of a map mission on ``solids`` with ``cfg.route.envelope_margin_mm``;
    None without a map or with the margin 0 (off)."""
    margin = cfg.route.envelope_margin_mm
    return None if solids is None or margin <= 0 else MapEnvelope(solids, margin)
