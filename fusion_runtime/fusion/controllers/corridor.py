"""R1, corridor centring: keep the robot on the corridor axis, parallel to it, travelling in
the axis sense that leads toward the goal.

q = signed distance to the axis (mm, + = axis on the robot's left), psi = direction of travel
along the axis relative to the heading (rad); kinematics dq/dt = v*sin(psi), dpsi/dt = -w.
v = v_nom*max(cos(psi), 0),   w = k_psi*sin(psi) + v*tanh(q/e0)/e0   (rad/s, sent in deg/s)
V = ln(cosh(q/e0)) + (1 - cos(psi)),   dV/dt = -k_psi*sin(psi)^2 <= 0.
Out of context without a corridor, when the goal lies more than ``release_deg`` off the
corridor (a junction: the corridor no longer leads there) or nearer than ``handover_mm``.
"""

from __future__ import annotations

import math

from fusion_runtime.fusion.controllers.base import ControllerCommand, FuzzyR, Pose, clip, toward_goal
from fusion_runtime.fusion.controllers.wall import line_energy
from fusion_runtime.fusion.perception import Percept
from fusion_runtime.fusion.settings import ControllersConfig

__all__ = ["CorridorController"]

_OUT = ControllerCommand(0.0, 0.0, 0.0, False)


class CorridorController:
    """In context only when the percept holds a corridor that leads toward the goal."""

    name = "corridor"
    __slots__ = ("_r_v", "_r_w", "_e0", "_k", "_v", "_w_max", "_release", "_handover")

    def __init__(self, cfg: ControllersConfig) -> None:
        c = cfg.corridor
        self._r_v, self._r_w = c.r_scale_v, c.r_scale_w
        self._e0 = c.e0_mm
        self._k = c.k_psi
        self._v = min(c.v_mm_s, cfg.v_max_mm_s)
        self._w_max = cfg.w_max_deg_s
        self._release = math.radians(cfg.goal_release_deg)
        self._handover = cfg.goal_handover_mm

    def constants(self) -> dict[str, float]:
        """The law's constants as the C cycle reads them (mm, 1/s, mm/s, deg/s, rad)."""
        return {"corridor_e0": self._e0, "corridor_k": self._k, "corridor_v": self._v,
                "release": self._release, "handover": self._handover}

    def covariance(self, percept: Percept, fuzzy_r: FuzzyR) -> tuple[float, float]:
        """R1 of the fuzzy block (Table 1), scaled per channel by r_scale_v / r_scale_w."""
        r = fuzzy_r[0]
        return r * self._r_v, r * self._r_w

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Steer onto the corridor axis."""
        cor = percept.corridor
        if cor is None:
            return _OUT
        h = toward_goal(cor.angle_rad, pose, goal)
        if h.goal_off_rad > self._release or h.rho_mm < self._handover:
            return _OUT
        psi = h.psi_rad
        # the axis offset keeps its side when travelling the other way round
        q = cor.offset_mm
        c = math.cos(psi)
        v = self._v * (c if c > 0.0 else 0.0)
        w = self._k * math.sin(psi) + v * math.tanh(q / self._e0) / self._e0
        w_deg = clip(math.degrees(w), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, line_energy(q, self._e0, psi), True)
