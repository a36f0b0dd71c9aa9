"""Host-side robot state built from successive SIPs: ARIA-style odometry integration
(15-bit position deltas, heading deltas mod 4096), velocities, battery and sonar ranges.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .params import RobotParams
from .sip import FLAG_MOTORS, FLAG_SONAR_MASK, STALL_LEFT, STALL_RIGHT, Sip, SipTail

__all__ = ["RobotState"]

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
        for reading in sip.sonar:
            i = reading.number
            if i >= n:
                self.bad_sonar_numbers += 1
                continue
            mm = reading.raw_range * p.range_conv
            self.ranges_mm[i] = math.inf if mm >= p.sonar_max_range_mm else mm
            self.range_t[i] = t
            seen.append(i)
        self.last_sonar_numbers = tuple(seen)

    def fresh_ranges(self, now: float, max_age_s: float) -> FloatArray:
        """Copy of ``ranges_mm`` with nan where the reading is older than ``max_age_s``
        seconds at time ``now`` (or was never taken)."""
        # a never-read disc has range_t nan, and nan <= x is False: it comes out nan too
        return np.where(now - self.range_t <= max_age_s, self.ranges_mm, np.nan)
