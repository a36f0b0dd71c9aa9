"""R4, wall following at a reference distance from the nearest side wall.

e = d - d_ref (mm, d from the robot centre), psi = wall direction relative to the heading (rad),
s = +1 wall on the left, -1 on the right; straight-wall kinematics de/dt = s*v*sin(psi),
dpsi/dt = -w.
v = v_nom*max(cos(psi), 0),   w = k_psi*sin(psi) + s*v*tanh(e/e0)/e0   (rad/s, sent in deg/s)
V = ln(cosh(e/e0)) + (1 - cos(psi)),   dV/dt = -k_psi*sin(psi)^2 <= 0.
The wall is followed in the sense that leads toward the goal; out of context without a wall
within ``max_dist_mm``, when the goal lies more than ``release_deg`` off the wall's direction
or nearer than ``handover_mm``.
"""

from __future__ import annotations

import math

from fusion_runtime.fusion.controllers.base import ControllerCommand, FuzzyR, Pose, clip, toward_goal
from fusion_runtime.fusion.perception import Percept, WallEstimate
from fusion_runtime.fusion.settings import ControllersConfig

__all__ = ["WallController", "line_energy"]

_OUT = ControllerCommand(0.0, 0.0, 0.0, False)


def line_energy(e: float, e0: float, psi: float) -> float:
    """V = ln(cosh(e/e0)) + 1 - cos(psi), ~ 1/2 (e/e0)^2 + 1/2 psi^2 near zero (e, e0 mm)."""
    x = abs(e) / e0
    # ln(cosh x) = x + ln(1 + exp(-2x)) - ln 2, stable for large x
    return x + math.log1p(math.exp(-2.0 * x)) - math.log(2.0) + 1.0 - math.cos(psi)


class WallController:
    """Follows the nearer of the two side walls; out of context when none within max_dist_mm."""

    name = "wall"
    __slots__ = ("_r_v", "_r_w", "_d_ref", "_e0", "_k", "_max", "_v", "_w_max", "_release", "_handover")

    def __init__(self, cfg: ControllersConfig) -> None:
        w = cfg.wall
        self._r_v, self._r_w = w.r_scale_v, w.r_scale_w
        self._d_ref = w.d_ref_mm
        self._e0 = w.e0_mm
        self._k = w.k_psi
        self._max = w.max_dist_mm
        self._v = min(w.v_mm_s, cfg.v_max_mm_s)
        self._w_max = cfg.w_max_deg_s
        self._release = math.radians(cfg.goal_release_deg)
        self._handover = cfg.goal_handover_mm

    def constants(self) -> dict[str, float]:
        """The law's constants as the C cycle reads them (mm, 1/s, mm/s)."""
        return {"wall_d_ref": self._d_ref, "wall_e0": self._e0, "wall_k": self._k,
                "wall_max": self._max, "wall_v": self._v}

    def _pick(self, percept: Percept) -> WallEstimate | None:
        best = None
        for wall in (percept.wall_left, percept.wall_right):
            if wall is not None and wall.distance_mm <= self._max:
                if best is None or wall.distance_mm < best.distance_mm:
                    best = wall
        return best

    def covariance(self, percept: Percept, fuzzy_r: FuzzyR) -> tuple[float, float]:
        """R4 of the fuzzy block (Table 2), scaled per channel by r_scale_v / r_scale_w."""
        r = fuzzy_r[3]
        return r * self._r_v, r * self._r_w

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Hold ``d_ref_mm`` to the nearer wall, parallel to it."""
        wall = self._pick(percept)
        if wall is None:
            return _OUT
        h = toward_goal(wall.angle_rad, pose, goal)
        if h.goal_off_rad > self._release or h.rho_mm < self._handover:
            return _OUT
        e = wall.distance_mm - self._d_ref
        psi = h.psi_rad
        c = math.cos(psi)
        v = self._v * (c if c > 0.0 else 0.0)
        w = self._k * math.sin(psi) + wall.side * v * math.tanh(e / self._e0) / self._e0
        w_deg = clip(math.degrees(w), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, line_energy(e, self._e0, psi), True)
