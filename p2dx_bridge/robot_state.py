"""Host-side robot state built from successive SIPs: ARIA-style odometry integration
(15-bit position deltas, heading deltas mod 4096), velocities, battery and sonar ranges.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .params import RobotParams
from .sip import FLAG_MOTORS, FLAG_SONAR_MASK, STALL_LEFT, STALL_RIGHT, Sip, SipTail

__all__ = ["RobotState", "HOLD_MAX_TURN_RAD"]

# A held sonar reading is carried while the robot has turned by at most this angle (rad) since
# it was taken: the half-angle of a Pioneer sonar's beam (about 30 deg wide), so the disc
# still looks at the surface that echoed.
HOLD_MAX_TURN_RAD = math.radians(15.0)

_POS_MASK = 0x7FFF
_POS_MOD = 0x8000
_POS_JUMP = 0x1000
_TH_MOD = 4096
_TH_HALF = 2048

FloatArray = npt.NDArray[np.float64]


def _pos_delta(new: int, old: int) -> int:
    """ARIA: 15-bit masked difference, unwrapped when |d| > 0x1000."""
    d = (new & _POS_MASK) - (old & _POS_MASK)
    if d > _POS_JUMP:
        d -= _POS_MOD
    elif d < -_POS_JUMP:
        d += _POS_MOD
    return d


def _th_delta(new: int, old: int) -> int:
    """Heading difference in units, taken the short way round (-2048..2047)."""
    return (new - old + _TH_HALF) % _TH_MOD - _TH_HALF


class RobotState:
    """Latest robot state in host units (mm, mm/s, deg/s, rad, V, s).

    The pose starts at (0, 0, 0) at the first SIP; later position deltas are rotated by
    the first SIP's raw heading so that x points along the heading at connect (ARIA's
    encoder transform). ``ranges_mm[i]`` is the latest range of disc i (inf = no echo,
    raw range >= sonar_max_range_mm; nan = never read), ``range_t[i]`` the robot-clock time (s) of its SIP.
    ``range_pose[i]`` is the odometry pose (x mm, y mm, unwrapped heading rad) at that SIP,
    which ``held_ranges`` uses to carry an older reading to the current pose.
    """

    def __init__(self, params: RobotParams) -> None:
        self.params = params
        n = len(params.sonar_poses)
        self.x_mm = 0.0
        self.y_mm = 0.0
        self.th_unwrapped_rad = 0.0
        self.left_mm_s = 0.0
        self.right_mm_s = 0.0
        self.v_mm_s = 0.0
        self.w_deg_s = 0.0
        self.battery_v = 0.0
        self.stall_left = False
        self.stall_right = False
        self.motors_enabled = False
        self.sonar_enabled = False
        self.sips = 0
        self.last_sip_t = math.nan
        self.bad_sonar_numbers = 0
        self.last_sonar_numbers: tuple[int, ...] = ()
        self.ranges_mm: FloatArray = np.full(n, np.nan)
        self.range_t: FloatArray = np.full(n, np.nan)
        self.range_pose: FloatArray = np.full((n, 3), np.nan)
        poses = params.sonar_poses
        self._disc_xy: FloatArray = np.array([(q.x_mm, q.y_mm) for q in poses], dtype=float
                                             ).reshape(n, 2)
        self._disc_th: FloatArray = np.radians(np.array([q.th_deg for q in poses], dtype=float))
        # the same headings as floats, for the per-disc loop of held_ranges
        self._disc_th_rad: list[float] = self._disc_th.tolist()
        # per disc (x, y, cos th, sin th), for the few readings of one SIP without numpy
        self._disc_axes = [(q.x_mm, q.y_mm, math.cos(math.radians(q.th_deg)),
                            math.sin(math.radians(q.th_deg))) for q in poses]
        self._prev: Sip | None = None
        self._cos0 = 1.0
        self._sin0 = 0.0

    @property
    def heading_rad(self) -> float:
        """Heading normalised to (-pi, pi]."""
        th = math.remainder(self.th_unwrapped_rad, math.tau)
        return math.pi if th == -math.pi else th

    @property
    def th_rad(self) -> float:
        """Alias of ``heading_rad``."""
        return self.heading_rad

    def update(self, sip: Sip, t: float) -> None:
        """Fold in one SIP whose time on the robot clock is ``t`` (s, p2dx_bridge.clock)."""
        p = self.params
        prev = self._prev
        if prev is None:
            th0 = sip.thpos * p.angle_conv_rad
            self._cos0 = math.cos(th0)
            self._sin0 = math.sin(th0)
        else:
            dx = _pos_delta(sip.xpos, prev.xpos) * p.dist_conv
            dy = _pos_delta(sip.ypos, prev.ypos) * p.dist_conv
            self.x_mm += self._cos0 * dx + self._sin0 * dy
            self.y_mm += -self._sin0 * dx + self._cos0 * dy
            self.th_unwrapped_rad += _th_delta(sip.thpos, prev.thpos) * p.angle_conv_rad
        self._prev = sip
        self.left_mm_s = sip.lvel * p.vel_conv
        self.right_mm_s = sip.rvel * p.vel_conv
        self.v_mm_s = (self.left_mm_s + self.right_mm_s) / 2.0
        if sip.tail is SipTail.ARCOS:
            self.w_deg_s = sip.rotvel / 10.0
        else:
            self.w_deg_s = math.degrees((self.right_mm_s - self.left_mm_s) / 2.0 * p.diff_conv)
        self.battery_v = (sip.battery_x10 if sip.battery_x10 > 0 else sip.battery) / 10.0
        self.stall_left = bool(sip.stall & STALL_LEFT)
        self.stall_right = bool(sip.stall & STALL_RIGHT)
        self.motors_enabled = bool(sip.flags & FLAG_MOTORS)
        self.sonar_enabled = bool(sip.flags & FLAG_SONAR_MASK)
        self._update_sonar(sip, t)
        self.sips += 1
        self.last_sip_t = t

    def _update_sonar(self, sip: Sip, t: float) -> None:
        p = self.params
        n = len(self.ranges_mm)
        seen: list[int] = []
        pose = (self.x_mm, self.y_mm, self.th_unwrapped_rad)
        for reading in sip.sonar:
            i = reading.number
            if i >= n:
                self.bad_sonar_numbers += 1
                continue
            mm = reading.raw_range * p.range_conv
            self.ranges_mm[i] = math.inf if mm >= p.sonar_max_range_mm else mm
            self.range_t[i] = t
            self.range_pose[i] = pose
            seen.append(i)
        self.last_sonar_numbers = tuple(seen)

    def fresh_ranges(self, now: float, max_age_s: float) -> FloatArray:
        """Copy of ``ranges_mm`` with nan where the reading is older than ``max_age_s``
        seconds at time ``now`` (or was never taken)."""
        # a never-read disc has range_t nan, and nan <= x is False: it comes out nan too
        return np.where(now - self.range_t <= max_age_s, self.ranges_mm, np.nan)

    def echo_points(self, ranges: FloatArray, max_mm: float) -> FloatArray:
        """Where each disc's range in ``ranges`` (mm, one per disc) puts its echo, in the
        robot frame (mm; x forward, y left), for finite ranges up to ``max_mm``; shape (k, 2)."""
        keep = np.isfinite(ranges) & (ranges <= max_mm)
        r = ranges[keep]
        th = self._disc_th[keep]
        xy = self._disc_xy[keep]
        return np.column_stack((xy[:, 0] + r * np.cos(th), xy[:, 1] + r * np.sin(th)))

    def latest_echo_points(self, max_mm: float) -> list[tuple[float, float]]:
        """The echoes of the discs the latest SIP read (``last_sonar_numbers``), in the robot
        frame (mm; x forward, y left), those with a finite range up to ``max_mm``."""
        out: list[tuple[float, float]] = []
        ranges = self.ranges_mm
        axes = self._disc_axes
        for i in self.last_sonar_numbers:
            r = float(ranges[i])
            if r <= max_mm:  # False for inf (no echo) and nan
                x, y, c, s = axes[i]
                out.append((x + r * c, y + r * s))
        return out

    def held_ranges(self, now: float, fresh_s: float, hold_s: float,
                    max_turn_rad: float = HOLD_MAX_TURN_RAD) -> FloatArray:
        """The latest range of each disc (mm) at time ``now`` (s): as read while it is at most
        ``fresh_s`` seconds old, carried to the current pose while it is at most ``hold_s``
        old, nan after that (or when the disc was never read).

        A sonar echo comes back from a surface roughly normal to the beam, so an older reading
        is kept as the plane through its echo point, normal to the disc's axis when it was
        taken, and its range now is the disc's distance from that plane: driving toward an
        obstacle shortens it by the distance driven, driving along a wall leaves it as it was.
        The range is measured along the disc's axis now, i.e. that distance over the cosine
        of the turn since the reading, and only while the turn is at most ``max_turn_rad``
        (rad; default the beam's half-angle, 15 deg): past it the disc looks at another
        surface. A held reading is dropped (nan) once the disc has passed its plane or turned
        past that angle; a held "no echo" (inf) stays inf within it.
        """
        # A loop over the discs in floats: the same operations, in the same order, as the
        # whole-array form (bit for bit), at a third of its cost for 16 discs, and less again
        # in a paced loop, where every numpy call starts cold.
        out: list[float] | None = None  # the ranges so far, once some reading is old
        for i, stamp in enumerate(self.range_t.tolist()):
            age = now - stamp
            if not age > fresh_s:
                continue  # fresh, kept as read; or never read (nan), and nan in ranges_mm too
            if out is None:
                out = self.ranges_mm.tolist()
                poses = self.range_pose.tolist()
                th = self.th_unwrapped_rad
                c1, s1 = math.cos(th), math.sin(th)
            out[i] = self._carried(i, out[i], poses[i], age <= hold_s, th, c1, s1,
                                   max_turn_rad)
        return self.ranges_mm.copy() if out is None else np.array(out)

    def _carried(self, i: int, r: float, then: list[float], in_hold: bool, th: float,
                 c1: float, s1: float, max_turn_rad: float) -> float:
        """Disc ``i``'s reading ``r`` (mm), taken at odometry pose ``then`` (x mm, y mm,
        unwrapped heading rad), carried to the current pose (heading ``th`` rad with its
        cosine and sine): the range to the reading's plane, or nan once the reading is past
        the hold (``in_hold`` False), the robot has turned past ``max_turn_rad`` (rad) since,
        or the disc has passed the plane."""
        then_x, then_y, then_th = then
        turn = th - then_th
        if not (in_hold and abs(turn) <= max_turn_rad):
            return math.nan
        dx, dy, _, _ = self._disc_axes[i]
        c0, s0 = math.cos(then_th), math.sin(then_th)
        # how far the disc has moved (odometry frame) since its reading ...
        mx = self.x_mm + c1 * dx - s1 * dy - (then_x + c0 * dx - s0 * dy)
        my = self.y_mm + s1 * dx + c1 * dy - (then_y + s0 * dx + c0 * dy)
        # ... along its axis at the time of the reading, the normal of the plane; over the
        # cosine of the turn, the range along the axis now
        axis = then_th + self._disc_th_rad[i]
        cos_turn = math.cos(turn)
        if cos_turn <= 0.0:
            return math.nan  # a quarter turn or more (only with such a max_turn_rad): elsewhere
        carried = (r - (mx * math.cos(axis) + my * math.sin(axis))) / cos_turn
        return carried if carried > 0.0 else math.nan
