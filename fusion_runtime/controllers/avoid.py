"""R3, obstacle avoidance: turn until the nearest frontal obstacle is abeam, slowing with distance.

d = centre distance of the nearest obstacle (mm), phi = its bearing (rad); the robot turns away
from the obstacle's side s (s = +1 obstacle left): psi = phi - s*pi/2 (zero when abeam).
v = min(v_max*clip((d - d_stop)/(d_safe - d_stop), 0, 1), gamma*k_psi*d)
w = k_psi*psi + v*sin(phi)/d     => dpsi/dt = -k_psi*psi (point-obstacle kinematics)
V = 1/2*psi^2*(d_safe/d)^2,  dV/dt = psi^2*(d_safe/d)^2*(v*cos(phi)/d - k_psi) <= 0
since v <= gamma*k_psi*d with gamma < 1. In context while d < influence_mm.
"""

from __future__ import annotations

import math

from fusion_runtime.config import ControllersConfig
from fusion_runtime.controllers.base import ControllerCommand, Pose, clip
from fusion_runtime.perception import Percept

__all__ = ["AvoidController"]

_HALF_PI = 0.5 * math.pi
_OUT = ControllerCommand(0.0, 0.0, 0.0, False)


class AvoidController:
    """Obstacle avoidance from the front sonars' nearest echo."""

    name = "avoid"
    __slots__ = ("_infl", "_safe", "_stop", "_k", "_gamma", "_v_max", "_w_max")

    def __init__(self, cfg: ControllersConfig) -> None:
        a = cfg.avoid
        self._infl = a.influence_mm
        self._safe = a.d_safe_mm
        self._stop = a.d_stop_mm
        self._k = a.k_psi
        self._gamma = a.gamma
        self._v_max = cfg.v_max_mm_s
        self._w_max = cfg.w_max_deg_s

    def energy(self, d: float, psi: float) -> float:
        """V = 1/2 psi^2 (d_safe/d)^2 (d mm, psi rad)."""
        q = self._safe / d
        return 0.5 * psi * psi * q * q

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Steer tangent to the nearest obstacle; out of context when none within influence."""
        d = percept.obstacle_mm
        if not d < self._infl:  # also nan
            return _OUT
        d = max(d, 1.0)
        phi = percept.obstacle_bearing_rad
        if phi > 0.0:
            side = 1.0
        elif phi < 0.0:
            side = -1.0
        else:  # dead ahead: turn toward the more open side
            side = -1.0 if not percept.front_right_mm > percept.front_left_mm else 1.0
        psi = phi - side * _HALF_PI
        v = self._v_max * clip((d - self._stop) / (self._safe - self._stop), 0.0, 1.0)
        v = min(v, self._gamma * self._k * d)
        w = self._k * psi + v * math.sin(phi) / d
        w_deg = clip(math.degrees(w), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, self.energy(d, psi), True)
