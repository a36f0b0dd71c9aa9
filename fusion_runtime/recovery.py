"""Turns the body can sweep: the no-progress recovery and the guard on tight fused turns.

The fused controllers can settle into a standoff they do not leave by themselves: two of them
turning the robot back and forth on the spot, or a robot against a wall facing away from the
goal. When the no-progress watchdog sees no progress for its window, the loop may spend one
recovery before it ends the mission: the fusion steps aside, the robot turns on the spot to
face the open heading nearest the goal (or the route's active waypoint), and then the fusion
starts afresh. A heading is open when no echo lies in the lane the body would drive along it
for a metre: turning to face a wall with the goal behind it would only start the standoff
again, or drive the restarted fusion into that wall.

A P2DX does not turn inside its own footprint: the axle sits 210 mm behind the front and
301 mm ahead of the rear, so the rear corners reach 368 mm from the axle and sweep a wall the
front clears. The turn is planned against the latest sonar echoes in the robot frame: the body
(a rectangle, with a margin) is rotated through the turn in small steps and the turn is taken
only if no echo comes within the margin on the way. Headings are tried outward from the goal's
bearing, each in the shorter sense first; if none is open with a clear sweep there is no
recovery and the mission ends ``no_progress`` as before.

The same sweep check guards the fused command itself (:func:`guard_turn`). The controllers
see the world through the sonar distances and steer a point; none of them knows where the
body's corners go when the robot turns tightly. When the fused command is a tight turn, the
loop checks the next half second of it and its stop against the echoes: a turn that would
bring the body nearer to an echo than the margin goes the other way if that sense is clear.
Otherwise a forward command goes on straight and slowly while the lane ahead is open; else
the robot backs away straight while the lane behind it is open, which gives the next turn
room, and stops when it is not (the watchdogs then see no progress, and the recovery above
plans a turn that is clear, or the mission ends bounded). A map route's turn on the spot is
checked the same way, by the loop, before it is sent.

A guard that only refuses can hold the robot in a standoff: :class:`GuardStandoff` watches
how often it changes the commands and thins its margin for a while when it changes most.

Angles are in radians (CCW positive), lengths in mm, rates in deg/s.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Body", "sweep_is_clear", "clear_along", "open_ahead", "plan_turn", "RecoveryTurn",
           "guard_turn", "guard_horizon_s", "sip_gaps_s", "is_tight_turn", "GuardStandoff", "BODY_MARGIN_MM",
           "GUARD_RADIUS_MM", "GUARD_HORIZON_S"]

FloatArray = npt.NDArray[np.float64]

_STEP_RAD = math.radians(3.0)  # the body is checked every 3 deg of the turn
_SLACK_MM = 1.0  # odometry and rounding: a point may come this much nearer than allowed
_DONE_RAD = math.radians(6.0)  # the turn is done within this of its target heading
_MIN_RATE_DEG_S = 10.0  # the slowest a recovery turn goes, so its last degrees do not drag on
_HEADING_STEP_RAD = math.radians(10.0)  # headings tried, outward from the goal's bearing
_HEADINGS = 18  # steps each way: up to 180 deg off the bearing
_OPEN_REACH_MM = 1000.0  # a heading is open when its lane is free this far past the front
BODY_MARGIN_MM = 50.0  # the clearance (mm) a turn keeps to every echo
REVERSE_SIDE_MM = 20.0  # a straight reverse: how much wider than the body its lane is a side
# A fused command whose arc is tighter than this radius (mm) is a turn for the guard: its
# corners sweep more than its axle moves (the rear corners reach 368 mm on a P2DX).
GUARD_RADIUS_MM = 400.0
# The guards check this much of a command ahead (s), plus its stop, on a link that loses no
# SIP (guard_horizon_s: more on one that does) ...
GUARD_HORIZON_S = 0.5
_GUARD_MIN_DEG = 10.0  # ... and never less than this angle (deg)
# With neither sense clear, the robot backs away straight at this speed (mm/s) while the lane
# behind it is open this far (mm) past its rear, which gives the next turn room.
_GUARD_BACK_MM_S = 100.0
_GUARD_BACK_REACH_MM = 300.0
# Before that, a forward command goes on straight at most this fast (mm/s) while the lane
# ahead is open this far (mm) past the front: half a second at that speed and its stop at
# 300 mm/s^2 (the emulator's default deceleration) take about 110 mm.
_GUARD_STRAIGHT_MM_S = 150.0
_GUARD_STRAIGHT_REACH_MM = 300.0


@dataclass(frozen=True, slots=True)
class Body:
    """The robot's footprint about its axle (mm): front and rear lengths, half the width,
    and the clearance kept to every echo while turning."""

    front_mm: float
    rear_mm: float
    half_width_mm: float
    margin_mm: float = BODY_MARGIN_MM


def sweep_is_clear(points: FloatArray, turn_rad: float, body: Body,
                   radius_mm: float = 0.0) -> bool:
    """True if the body, turned from 0 to ``turn_rad``, brings no echo point (``points``:
    shape (n, 2), robot frame, x forward, y left) nearer than ``body.margin_mm`` to its
    outline, or, for a point already nearer than that, nearer than it is now.

    The turn is on the spot, or along an arc of signed ``radius_mm`` (forward speed over
    rotation rate: positive with the centre on the left for a left turn forward)."""
    if points.size == 0:
        return True
    # A point farther from the axle than the body reaches, plus the margin and what the
    # axle itself moves along the arc, stays beyond the margin all through the turn: only
    # the others need the step-by-step test (the same answer, for far fewer points).
    travel = min(2.0 * abs(radius_mm), abs(radius_mm * turn_rad))
    reach = math.hypot(max(body.front_mm, body.rear_mm), body.half_width_mm)
    far = reach + body.margin_mm + travel
    near = points[np.einsum("ij,ij->i", points, points) <= far * far]
    if near.size == 0:
        return True
    steps = max(1, math.ceil(abs(turn_rad) / _STEP_RAD))
    phi = np.linspace(0.0, turn_rad, steps + 1)
    # the axle's position after turning phi along the arc
    return clear_along(near, radius_mm * np.sin(phi), radius_mm * (1.0 - np.cos(phi)), phi, body)


def clear_along(points: FloatArray, ax_mm: FloatArray, ay_mm: FloatArray, phi_rad: FloatArray,
                body: Body) -> bool:
    """True if the body, moved through the poses (``ax_mm``, ``ay_mm``, ``phi_rad``; the
    first the present pose, robot frame), brings no echo point (``points``: shape (n, 2),
    robot frame) nearer than ``body.margin_mm`` to its outline, or, for a point already
    nearer than that, nearer than it is now; and no point inside it after the first pose."""
    c, s = np.cos(phi_rad)[:, None], np.sin(phi_rad)[:, None]
    px = points[:, 0][None, :] - ax_mm[:, None]
    py = points[:, 1][None, :] - ay_mm[:, None]
    # Turning the robot by phi is turning the points by -phi in its frame.
    x = c * px + s * py
    y = -s * px + c * py
    # distance from each point to the rectangle (0 inside it), at each pose
    dx = np.maximum(np.maximum(-body.rear_mm - x, x - body.front_mm), 0.0)
    dy = np.maximum(np.abs(y) - body.half_width_mm, 0.0)
    dist = np.hypot(dx, dy)
    allowed = np.minimum(dist[0], body.margin_mm) - _SLACK_MM
    return bool((dist >= allowed[None, :]).all() and (dist[1:] > 0.0).all())


def open_ahead(points: FloatArray, heading_rad: float, body: Body, reach_mm: float) -> bool:
    """True if no echo (robot frame) lies in the lane the body would drive along heading
    ``heading_rad`` (robot frame) for ``reach_mm`` past its front, margin included."""
    if points.size == 0:
        return True
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    along = c * points[:, 0] + s * points[:, 1]
    across = -s * points[:, 0] + c * points[:, 1]
    lane = ((along > 0.0) & (along < body.front_mm + reach_mm)
            & (np.abs(across) < body.half_width_mm + body.margin_mm))
    return not bool(lane.any())


def clear_behind(points: FloatArray, body: Body, distance_mm: float,
                 side_mm: float = REVERSE_SIDE_MM) -> bool:
    """True if no echo (robot frame) lies in the lane the body would reverse straight through
    for ``distance_mm`` behind its rear (``body.margin_mm`` past that). A straight line keeps
    every point beside the body as far from its side as it is, so the lane is only ``side_mm``
    wider than the body a side (the sonar's noise), not the turn's margin."""
    if points.size == 0:
        return True
    lane = ((points[:, 0] < 0.0) & (points[:, 0] > -(body.rear_mm + distance_mm + body.margin_mm))
            & (np.abs(points[:, 1]) < body.half_width_mm + side_mm))
    return not bool(lane.any())


def plan_turn(points: FloatArray, bearing_rad: float, body: Body,
              reach_mm: float = _OPEN_REACH_MM) -> float | None:
    """The turn (rad, signed) toward the open heading nearest ``bearing_rad`` (robot frame).

    Headings are tried from the bearing outwards in 10 deg steps; one is taken when its lane
    is open for ``reach_mm`` (:func:`open_ahead`) and a turn to it sweeps clear, the shorter
    sense first. None when no heading qualifies."""
    for k in range(_HEADINGS + 1):
        for side in ((0.0,) if k == 0 else (1.0, -1.0)):
            if k == _HEADINGS and side < 0.0:
                continue  # +180 and -180 deg are one heading
            heading = math.remainder(bearing_rad + side * k * _HEADING_STEP_RAD, math.tau)
            if not open_ahead(points, heading, body, reach_mm):
                continue
            other = heading - math.copysign(math.tau, heading) if heading != 0.0 else 0.0
            for turn in (heading, other):
                if sweep_is_clear(points, turn, body):
                    return turn
    return None


class RecoveryTurn:
    """One planned turn on the spot for ``body``, followed on the odometry heading
    (unwrapped, rad)."""

    def __init__(self, start_th_rad: float, turn_rad: float, max_rate_deg_s: float,
                 started_s: float, body: Body) -> None:
        self.target_rad = start_th_rad + turn_rad
        self.turn_rad = turn_rad
        self.max_rate_deg_s = max_rate_deg_s
        self.started_s = started_s
        self.body = body
        # a bound on the turn's time (s): at the slowest rate, plus slack for lost SIPs
        self.limit_s = math.degrees(abs(turn_rad)) / _MIN_RATE_DEG_S + 5.0

    def left_rad(self, th_rad: float) -> float:
        """What is left of the turn (rad, signed) at unwrapped heading ``th_rad``."""
        return self.target_rad - th_rad

    def rate(self, th_rad: float, t: float) -> float | None:
        """Rotation to command now (deg/s), or None when the turn is done or out of time."""
        left = self.left_rad(th_rad)
        if abs(left) <= _DONE_RAD or t - self.started_s > self.limit_s:
            return None
        if left * self.turn_rad < 0.0:
            return None  # past the target (a late SIP): do not turn back
        # proportional and saturated
        w = max(_MIN_RATE_DEG_S, min(self.max_rate_deg_s, 2.0 * math.degrees(abs(left))))
        return math.copysign(w, left)


def is_tight_turn(vel_mm_s: float, rvel_deg_s: float) -> bool:
    """True for a command (mm/s, deg/s) that turns on an arc tighter than
    ``GUARD_RADIUS_MM``: the commands :func:`guard_turn` checks."""
    return rvel_deg_s != 0.0 and abs(vel_mm_s) < GUARD_RADIUS_MM * math.radians(abs(rvel_deg_s))


def sip_gaps_s(sip_times_s: Sequence[float]) -> tuple[float, float] | None:
    """The shortest and the longest gap (s) between the SIPs received at ``sip_times_s``
    (s, oldest first), or None with fewer than three: the shortest is the SIP cycle, and a
    longer one is SIPs that went missing."""
    if len(sip_times_s) < 3:
        return None
    gaps = np.diff(np.asarray(sip_times_s, dtype=np.float64))
    return float(gaps.min()), float(gaps.max())


def guard_horizon_s(sip_times_s: Sequence[float]) -> float:
    """How far ahead the guards check a command (s): ``GUARD_HORIZON_S``, plus how much the
    longest gap between the SIPs received at ``sip_times_s`` (s, oldest first; the last
    dozens) exceeds the shortest, the SIP cycle. A command stays in force until the next
    one, and the next one goes out only with the next SIP that gets through: on a link that
    drops or garbles SIPs the robot may drive on one command for a second. (A gap longer than
    ``link.sip_timeout_s`` is a lost link, and a reconnect starts the times afresh.)"""
    gaps = sip_gaps_s(sip_times_s)
    if gaps is None:
        return GUARD_HORIZON_S
    return GUARD_HORIZON_S + max(0.0, gaps[1] - gaps[0])


def guard_turn(points: FloatArray, vel_mm_s: float, rvel_deg_s: float, w_now_deg_s: float,
               body: Body, rot_accel_deg_s2: float,
               horizon_s: float = GUARD_HORIZON_S) -> tuple[float, float, str | None]:
    """The command (mm/s, deg/s) to send for the fused (``vel_mm_s``, ``rvel_deg_s``), and a
    note when the guard changed it.

    Only tight turns are checked, those whose arc's radius is under ``GUARD_RADIUS_MM``: the
    next ``horizon_s`` of the turn (:func:`guard_horizon_s`) and the angle it then needs to
    stop at
    ``rot_accel_deg_s2`` (at least 10 deg) must sweep clear of the echo points (robot
    frame, mm; :func:`sweep_is_clear`). If it does not, the same command turning the other
    way is taken when its sweep is clear and the robot, turning at ``w_now_deg_s``, can
    stop its present turn clear first; else a forward command goes on straight at up to
    150 mm/s while the lane ahead is open for 300 mm; else the robot backs straight away at
    100 mm/s while the lane behind it is open for 300 mm, and stops (0, 0) when it is not."""
    if not is_tight_turn(vel_mm_s, rvel_deg_s):
        return vel_mm_s, rvel_deg_s, None
    radius = vel_mm_s / math.radians(rvel_deg_s)
    ahead_deg = max(abs(rvel_deg_s) * horizon_s
                    + rvel_deg_s * rvel_deg_s / (2.0 * rot_accel_deg_s2), _GUARD_MIN_DEG)
    ahead = math.copysign(math.radians(ahead_deg), rvel_deg_s)
    if sweep_is_clear(points, ahead, body, radius):
        return vel_mm_s, rvel_deg_s, None
    # Turning the other way first means stopping the present turn, if it goes this way.
    coast_deg = w_now_deg_s * w_now_deg_s / (2.0 * rot_accel_deg_s2)
    coast = math.copysign(math.radians(coast_deg), w_now_deg_s)
    if ((coast * ahead <= 0.0 or sweep_is_clear(points, coast, body, radius))
            and sweep_is_clear(points, -ahead, body, -radius)):
        return vel_mm_s, -rvel_deg_s, "turn guard: reversed"
    # Neither sense: a forward command goes on straight and slowly while the lane ahead is
    # open, which leaves a standoff between an avoiding turn and a doorway ahead.
    if vel_mm_s > 0.0 and open_ahead(points, 0.0, body, _GUARD_STRAIGHT_REACH_MM):
        return min(vel_mm_s, _GUARD_STRAIGHT_MM_S), 0.0, "turn guard: straight"
    # Looking backwards the rear is the body's front.
    behind = Body(body.rear_mm, body.front_mm, body.half_width_mm, body.margin_mm)
    if open_ahead(points, math.pi, behind, _GUARD_BACK_REACH_MM):
        return -_GUARD_BACK_MM_S, 0.0, "turn guard: backing"
    return 0.0, 0.0, "turn guard: held"


class GuardStandoff:
    """Thins the turn guard's margin for a while when it has changed most commands.

    The guard keeps the body's corners off what the sonar saw; it does not plan. Where the
    fused controllers keep asking for a turn the guard refuses (a robot crosswise in a narrow
    passage, R3 turning away from a door post that R2 steers through), each cycle the guard
    holds, backs or reverses, the controllers ask again, and the robot stands until the
    no-progress watchdog ends the mission. When the guard changed at least ``share`` of the
    cycles of the last ``window_s`` seconds (robot time), it stands aside for ``aside_s``:
    the sweeps are then checked with ``aside_margin_mm`` instead of the body's margin, so the
    robot may pass what it turns by closer, but not into it."""

    def __init__(self, window_s: float = 3.0, share: float = 0.8, aside_s: float = 2.0,
                 aside_margin_mm: float = 10.0) -> None:
        self.window_s = window_s
        self.share = share
        self.aside_s = aside_s
        self.aside_margin_mm = aside_margin_mm
        self.aside_until = -math.inf
        self._cycles: deque[tuple[float, bool]] = deque()
        self._changed = 0  # how many of _cycles the guard changed (kept as they come and go)

    def active(self, t: float) -> bool:
        """True while the guard keeps its full margin at robot time ``t`` (s)."""
        return t >= self.aside_until

    def margin_mm(self, t: float, full_mm: float) -> float:
        """The margin (mm) the sweeps keep at robot time ``t`` (s)."""
        return full_mm if t >= self.aside_until else min(full_mm, self.aside_margin_mm)

    def record(self, t: float, changed: bool) -> bool:
        """Note a guarded cycle at robot time ``t`` (s), ``changed`` if the guard changed its
        command; True when this cycle starts a stand-aside."""
        cycles = self._cycles
        cycles.append((t, changed))
        self._changed += changed
        while cycles[0][0] < t - self.window_s:  # the one just added always stays
            self._changed -= cycles.popleft()[1]
        if t - cycles[0][0] < self.window_s * 0.9:
            return False  # not a whole window seen yet
        if self._changed < self.share * len(cycles):
            return False
        self.aside_until = t + self.aside_s
        cycles.clear()
        self._changed = 0
        return True

