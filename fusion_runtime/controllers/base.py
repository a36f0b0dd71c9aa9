"""Common controller protocol, the command record, the pose type and small angle helpers.

Every controller maps (percept, pose, goal) to a ``ControllerCommand``: v (mm/s), w (deg/s,
CCW positive), its normalized Lyapunov energy V >= 0 and whether it is in context.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from fusion_runtime.perception import Percept

__all__ = ["Pose", "ControllerCommand", "Controller", "wrap_angle", "clip"]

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
