"""R3, obstacle avoidance: pass the nearest obstacle in the robot's path on a clearance circle.

P = the nearest echo ahead within ``path_half_width_mm`` of the heading line (robot frame),
d = |P| (mm), phi = its bearing (rad), s = +1 when P is left of the heading line (pass it on
the right), c = pass_clearance_mm. The tangent from the robot to the circle of radius c about P
leaves at psi_d = phi - s*asin(min(c/d, 1)) relative to the heading; when the heading already
clears the circle, psi_d = 0.
w = k_psi*psi_d (rad/s, sent in deg/s),  v = v_max*clip((d - d_stop)/(d_slow - d_stop), 0, 1)
V = 1/2*psi_d^2*(d_safe/d)^2: with a static P, psi_d changes only through the turn
(dpsi_d/dt = -w for the heading part), so dV/dt = -k_psi*psi_d^2*(d_safe/d)^2 + O(v/d), and the
speed bound near d_stop keeps the approach term small. Out of context when nothing is in the
path within ``influence_mm`` or every echo in the path lies beyond the goal.
"""

from __future__ import annotations

import math

from fusion_runtime.fusion.controllers.base import ControllerCommand, FuzzyR, Pose, clip
from fusion_runtime.fusion.perception import Percept
from fusion_runtime.fusion.settings import ControllersConfig

__all__ = ["AvoidController"]

_HALF_PI = 0.5 * math.pi
_OUT = ControllerCommand(0.0, 0.0, 0.0, False)
_BEYOND_GOAL_MM = 300.0  # an echo this far past the goal does not need avoiding
_DEAD_AHEAD_MM = 100.0  # |lateral| below this: pass on the more open side


class AvoidController:
    """Obstacle avoidance from the front sonars' echoes."""

    name = "avoid"
    __slots__ = ("_r_v", "_r_w", "_infl", "_half", "_clear", "_slow", "_stop", "_safe", "_k",
                 "_v_max", "_w_max")

    def __init__(self, cfg: ControllersConfig) -> None:
        a = cfg.avoid
        self._r_v, self._r_w = a.r_scale_v, a.r_scale_w
        self._infl = a.influence_mm
        self._half = a.path_half_width_mm
        self._clear = a.pass_clearance_mm
        self._slow = a.d_slow_mm
        self._stop = a.d_stop_mm
        self._safe = a.d_safe_mm
        self._k = a.k_psi
        self._v_max = cfg.v_max_mm_s
        self._w_max = cfg.w_max_deg_s

    def constants(self) -> dict[str, float]:
        """The law's constants as the C cycle reads them (mm, 1/s)."""
        return {"avoid_influence": self._infl, "avoid_half_width": self._half,
                "avoid_clearance": self._clear, "avoid_slow": self._slow, "avoid_stop": self._stop,
                "avoid_safe": self._safe, "avoid_k": self._k, "avoid_beyond_goal": _BEYOND_GOAL_MM,
                "avoid_dead_ahead": _DEAD_AHEAD_MM}

    def energy(self, d: float, psi: float) -> float:
        """V = 1/2 psi^2 (d_safe/d)^2 (d mm, psi rad)."""
        q = self._safe / d
        return 0.5 * psi * psi * q * q

    def _in_path(self, percept: Percept, rho: float) -> tuple[float, float] | None:
        best: tuple[float, float] | None = None
        best_d = self._infl
        limit = rho + _BEYOND_GOAL_MM
        for px, py in percept.echoes:
            if px <= 0.0 or abs(py) >= self._half:
                continue
            d = math.hypot(px, py)
            if d < best_d and d < limit:
                best, best_d = (px, py), d
        return best

    def covariance(self, percept: Percept, fuzzy_r: FuzzyR) -> tuple[float, float]:
        """R3 of the fuzzy block (Table 2), scaled per channel by r_scale_v / r_scale_w."""
        r = fuzzy_r[2]
        return r * self._r_v, r * self._r_w

    def command(self, percept: Percept, pose: Pose, goal: tuple[float, float]) -> ControllerCommand:
        """Steer onto the tangent of the clearance circle of the obstacle in the path."""
        dx, dy = goal[0] - pose.x_mm, goal[1] - pose.y_mm
        rho = math.hypot(dx, dy)
        p = self._in_path(percept, rho)
        if p is None:
            return _OUT
        px, py = p
        d = max(math.hypot(px, py), 1.0)
        phi = math.atan2(py, px)
        if abs(py) > _DEAD_AHEAD_MM:
            side = 1.0 if py > 0.0 else -1.0
        else:
            fl, fr = percept.front_left_mm, percept.front_right_mm
            if fl == fr or (fl != fl and fr != fr):
                goal_left = math.sin(math.atan2(dy, dx) - pose.th_rad) > 0.0
                side = -1.0 if goal_left else 1.0
            else:
                # pass on the side with more room: the obstacle counts as being on the other
                side = 1.0 if not fl > fr else -1.0
        delta = math.asin(min(self._clear / d, 1.0))
        psi = phi - side * delta
        if psi * side > 0.0:  # the heading already clears the circle
            psi = 0.0
        v = self._v_max * clip((d - self._stop) / (self._slow - self._stop), 0.0, 1.0)
        w_deg = clip(math.degrees(self._k * psi), -self._w_max, self._w_max)
        return ControllerCommand(v, w_deg, self.energy(d, psi), True)
