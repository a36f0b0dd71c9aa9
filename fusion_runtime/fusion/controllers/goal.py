"""R2, point-to-point (goal seeking): a polar-coordinate law with a Lyapunov energy.

rho = distance to the goal (mm), alpha = bearing of the goal relative to the heading (rad).
v = v_max*tanh(rho/k_rho)*clip(cos(alpha)/cos(full_speed), 0, 1)   (forward only; full
    speed while the goal is within +-full_speed_deg of the heading)
w = k_alpha*alpha + v*sin(alpha)/rho            (rad/s, sent in deg/s)
V = 1/2*(rho/rho0)^2 + 1/2*alpha^2,  dV/dt = -rho*v*cos(alpha)/rho0^2 - k_alpha*alpha^2 <= 0
(v > 0 only where cos(alpha) > 0).
"""

from __future__ import annotations

import math

from fusion_runtime.fusion.controllers.base import ControllerCommand, FuzzyR, Pose, clip, wrap_angle
from fusion_runtime.fusion.perception import Percept
from fusion_runtime.fusion.settings import ControllersConfig

__all__ = ["GoalController"]


class GoalController:
    """Always in context (the paper's goal seeking is never out of context)."""

    name = "goal"
    __slots__ = ("_r_v", "_r_w", "_k_rho", "_k_a", "_rho0", "_stop", "_v_max", "_w_max", "_cos_full")

    def __init__(self, cfg: ControllersConfig) -> None:
        g = cfg.goal
        self._r_v, self._r_w = g.r_scale_v, g.r_scale_w
        self._k_rho = g.k_rho_mm
        self._k_a = g.k_alpha
        self._rho0 = g.rho0_mm
        self._stop = g.stop_radius_mm
        self._v_max = cfg.v_max_mm_s
        self._w_max = cfg.w_max_deg_s
        self._cos_full = math.cos(math.radians(g.full_speed_deg))

    def constants(self) -> dict[str, float]:
        """The law's constants as the C cycle reads them (mm, 1/s, mm/s, deg/s)."""
        return {"goal_k_rho": self._k_rho, "goal_k_alpha": self._k_a, "goal_rho0": self._rho0,
                "goal_stop": self._stop, "goal_cos_full": self._cos_full, "v_max": self._v_max,
                "w_max": self._w_max}

    def energy(self, rho: float, alpha: float) -> float:
        """V = 1/2 (rho/rho0)^2 + 1/2 alpha^2 (rho mm, alpha rad)."""
        r = rho / self._rho0
        return 0.5 * (r * r + alpha * alpha)

    def covariance(self, percept: Percept, fuzzy_r: FuzzyR) -> tuple[float, float]:
        """R2 of the fuzzy block (Table 2), scaled per channel by r_scale_v / r_scale_w."""
        r = fuzzy_r[1]
        return r * self._r_v, r * self._r_w

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Drive toward ``goal`` (mm); stops inside ``stop_radius_mm``."""
        dx = goal[0] - pose.x_mm
        dy = goal[1] - pose.y_mm
        rho = math.hypot(dx, dy)
        if rho < self._stop:
            return ControllerCommand(0.0, 0.0, self.energy(rho, 0.0), True)
        alpha = wrap_angle(math.atan2(dy, dx) - pose.th_rad)
        c = math.cos(alpha)
        v = self._v_max * math.tanh(rho / self._k_rho) * clip(c / self._cos_full, 0.0, 1.0)
        w = self._k_a * alpha + v * math.sin(alpha) / rho
        w_deg = clip(math.degrees(w), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, self.energy(rho, alpha), True)
