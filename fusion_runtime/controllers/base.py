"""Common controller protocol, the command record, the pose type and small angle helpers.

Every controller maps (percept, pose, goal) to a ``ControllerCommand``: v (mm/s), w (deg/s,
CCW positive), its normalized Lyapunov energy V >= 0 and whether it is in context.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from fusion_runtime.perception import Percept

__all__ = [
    "Pose", "ControllerCommand", "Controller", "wrap_angle", "clip", "AxisGoal",
    "axis_toward_goal", "leads_to_goal",
]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class Pose:
    """Robot pose in the odometry frame: mm, mm, rad (CCW)."""

    x_mm: float
    y_mm: float
    th_rad: float


@dataclass(frozen=True, slots=True)
class ControllerCommand:
    """One controller's output: v mm/s, w deg/s, energy V (dimensionless), in_context."""

    v_mm_s: float
    w_deg_s: float
    energy: float
    in_context: bool


class Controller(Protocol):
    """What the fusion core needs from a controller."""

    name: str

    def command(
        self, percept: Percept, pose: Pose, goal: tuple[float, float]
    ) -> ControllerCommand:
        """Compute this cycle's command; ``goal`` is (x_mm, y_mm) in the odometry frame."""
        ...


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def clip(x: float, lo: float, hi: float) -> float:
    """Clamp ``x`` to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True, slots=True)
class AxisGoal:
    """A line (wall or corridor axis) oriented toward the goal, in the robot frame.

    psi_rad: direction of travel along the line relative to the heading, wrapped to [-pi, pi)
    (the line direction flipped by pi when the goal lies behind it); flipped: whether it was;
    along_mm / lateral_mm: goal position along that direction / to its left (mm);
    rho_mm: goal distance (mm).
    """

    psi_rad: float
    flipped: bool
    along_mm: float
    lateral_mm: float
    rho_mm: float


def axis_toward_goal(psi: float, pose: Pose, goal: tuple[float, float]) -> AxisGoal:
    """Orient the line at ``psi`` (rad, robot frame) so that travelling along it nears ``goal``."""
    dx = goal[0] - pose.x_mm
    dy = goal[1] - pose.y_mm
    c, s = math.cos(pose.th_rad), math.sin(pose.th_rad)
    gx, gy = c * dx + s * dy, -s * dx + c * dy  # goal in the robot frame
    cp, sp = math.cos(psi), math.sin(psi)
    along = gx * cp + gy * sp
    lateral = -gx * sp + gy * cp
    flipped = along < 0.0
    if flipped:
        psi, along, lateral = wrap_angle(psi + math.pi), -along, -lateral
    return AxisGoal(psi, flipped, along, lateral, math.hypot(dx, dy))


def leads_to_goal(ag: AxisGoal, release_rad: float, handover_mm: float) -> bool:
    """Following the line still brings the goal nearer: the goal is not within ``release_rad``
    of abeam and farther than ``handover_mm`` (mm); otherwise goal seeking takes over."""
    if ag.rho_mm < handover_mm:
        return False
    return math.atan2(abs(ag.lateral_mm), ag.along_mm) < release_rad
