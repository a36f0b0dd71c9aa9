"""R3, obstacle avoidance: steer tangent to a clearance circle around the nearest obstacle.

d = centre distance of the nearest frontal echo (mm), phi = its bearing (rad), s = +1 when the
obstacle is on the left (dead ahead: the more open side). delta = asin(min(1, c/d)) is the
bearing at which a straight path passes the obstacle at the clearance c. On a collision course
(|phi| < delta) psi = phi - s*delta; otherwise the straight path passes it and R3 is out of context.
v = min(v_max*clip((d - d_stop)/(d_safe - d_stop), 0, 1), gamma*k_psi*d),
w = k_psi*psi + v*sin(phi)/d - s*v*cos(phi)*ddelta  (ddelta = c/(d*sqrt(d^2 - c^2)), the growth
of delta as d shrinks)  => dpsi/dt = -k_psi*psi.
V = 1/2*psi^2*(d_safe/d)^2,  dV/dt = psi^2*(d_safe/d)^2*(v*cos(phi)/d - k_psi) <= 0.
In context while d < influence_mm, the obstacle is nearer than the goal (one behind the goal is
not in the way) and on a collision course.
"""

from __future__ import annotations

import math

from fusion_runtime.config import ControllersConfig
from fusion_runtime.controllers.base import ControllerCommand, Pose, clip
from fusion_runtime.perception import Percept

__all__ = ["AvoidController"]

_OUT = ControllerCommand(0.0, 0.0, 0.0, False)


class AvoidController:
    """Obstacle avoidance from the front sonars' nearest echo."""

    name = "avoid"
    __slots__ = ("_infl", "_safe", "_stop", "_k", "_gamma", "_v_max", "_w_max", "_c")

    def __init__(self, cfg: ControllersConfig) -> None:
        a = cfg.avoid
        self._infl = a.influence_mm
        self._safe = a.d_safe_mm
        self._stop = a.d_stop_mm
        self._k = a.k_psi
        self._gamma = a.gamma
        self._c = a.clearance_mm
        self._v_max = cfg.v_max_mm_s
        self._w_max = cfg.w_max_deg_s

    def energy(self, d: float, psi: float) -> float:
        """V = 1/2 psi^2 (d_safe/d)^2 (d mm, psi rad)."""
        q = self._safe / d
        return 0.5 * psi * psi * q * q

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Steer around the nearest obstacle; out of context when none within influence or it
        lies beyond the goal."""
        d = percept.obstacle_mm
        if not d < self._infl:  # also nan
            return _OUT
        if d > math.hypot(goal[0] - pose.x_mm, goal[1] - pose.y_mm):
            return _OUT
        d = max(d, 1.0)
        phi = percept.obstacle_bearing_rad
        if phi > 0.0:
            side = 1.0
        elif phi < 0.0:
            side = -1.0
        else:  # dead ahead: turn toward the more open side
            side = -1.0 if not percept.front_right_mm > percept.front_left_mm else 1.0
        c = self._c
        delta = math.asin(c / d) if d > c else 0.5 * math.pi
        if abs(phi) >= delta:  # the straight path clears it: nothing to avoid
            return _OUT
        psi = phi - side * delta
        v = self._v_max * clip((d - self._stop) / (self._safe - self._stop), 0.0, 1.0)
        v = min(v, self._gamma * self._k * d)
        root = math.sqrt(max(d * d - c * c, 0.04 * c * c))
        w = self._k * psi + v * math.sin(phi) / d - side * v * math.cos(phi) * c / (d * root)
        w_deg = clip(math.degrees(w), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, self.energy(d, psi), True)
