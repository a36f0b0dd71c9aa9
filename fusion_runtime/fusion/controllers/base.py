"""The controller protocol, the command record, the pose type and small angle helpers.

Every controller maps (percept, pose, goal) to a ``ControllerCommand``: v (mm/s), w (deg/s,
CCW positive), its normalized Lyapunov energy V >= 0 and whether it is in context; and gives
the covariance (R_v, R_w) the fusion weighs its command with (docs/extending.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from fusion_runtime.fusion.perception import Percept
from p2dx_records import quick_init

__all__ = ["Pose", "ControllerCommand", "Controller", "FuzzyR", "wrap_angle", "clip", "Heading",
           "toward_goal", "REVERSE_MARGIN_RAD"]

_TWO_PI = 2.0 * math.pi
#: toward_goal keeps the sense the robot faces unless the other is this much closer (rad)
REVERSE_MARGIN_RAD = math.radians(20.0)


@quick_init
@dataclass(frozen=True, slots=True)
class Pose:
    """Robot pose in the odometry frame: mm, mm, rad (CCW)."""

    x_mm: float
    y_mm: float
    th_rad: float


@quick_init
@dataclass(frozen=True, slots=True)
class ControllerCommand:
    """One controller's output: v mm/s, w deg/s, energy V (dimensionless), in_context."""

    v_mm_s: float
    w_deg_s: float
    energy: float
    in_context: bool


#: The fuzzy block's R1..R4 (corridor, goal, avoid, wall) of a cycle: dimensionless, normalized
#: (the singletons of ``fuzzy.singletons``, 0.01 .. 100 by default)
FuzzyR = tuple[float, float, float, float]


class Controller(Protocol):
    """One controller of the architecture, as ``FusionCore`` runs it each cycle.

    A class named in ``fusion.controllers`` is called once with the ``controllers`` section
    (``ControllersConfig``: the output bounds ``v_max_mm_s``, ``w_max_deg_s`` and the built-ins'
    gains) and must give:

    ``name``: unique among the configured controllers; the records, the supervisor's
    ``never_eliminate`` and ``fusion.priority`` use it.

    ``command(percept, pose, goal)``: this cycle's ``ControllerCommand``. ``percept``: the
    sonar's distances and structures (mm, rad, robot frame: x forward, y left); ``pose``: mm,
    mm, rad in the odometry frame; ``goal``: (x_mm, y_mm) in the same frame. The command's
    ``v_mm_s`` is mm/s (forward +) and ``w_deg_s`` deg/s (CCW +), each within the bounds;
    ``energy`` is the law's Lyapunov function V >= 0 (dimensionless, of the order of 1 away
    from its set point), which the supervisor watches for growth; ``in_context`` False keeps
    the command out of the fusion this cycle (and out of the total energy).

    ``covariance(percept, fuzzy_r)``: the (R_v, R_w) the fusion weighs the command with, per
    channel, dimensionless and > 0 on the fuzzy block's scale (``fuzzy_r``: R1..R4 of this
    cycle, ``FuzzyR``); lower is more trusted, ``inf`` never fused. Asked only while the
    controller is in context and not eliminated.
    """

    name: str

    def command(
        self, percept: Percept, pose: Pose, goal: tuple[float, float]
    ) -> ControllerCommand:
        """Compute this cycle's command; ``goal`` is (x_mm, y_mm) in the odometry frame."""
        ...

    def covariance(self, percept: Percept, fuzzy_r: FuzzyR) -> tuple[float, float]:
        """(R_v, R_w) for this cycle's command (dimensionless, > 0; inf: not fused)."""
        ...


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def clip(x: float, lo: float, hi: float) -> float:
    """Clamp ``x`` to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


@quick_init
@dataclass(frozen=True, slots=True)
class Heading:
    """A structure's direction of travel chosen toward the goal.

    psi_rad: direction to follow relative to the current heading (rad, CCW);
    goal_off_rad: angle between that direction and the goal bearing (rad, >= 0);
    rho_mm: distance to the goal (mm).
    """

    psi_rad: float
    goal_off_rad: float
    rho_mm: float


def toward_goal(line_rad: float, pose: Pose, goal: tuple[float, float]) -> Heading:
    """Pick the direction along a line (given relative to the heading, either sense) that
    points more toward the goal.

    A wall or corridor gives a line, not a direction; of its two senses the one closer to
    the goal bearing is the one worth following (an unknown environment gives no better
    information). ``goal_off_rad`` lets a controller declare itself out of context when
    following the line no longer leads toward the goal (e.g. at a junction).
    """
    dx = goal[0] - pose.x_mm
    dy = goal[1] - pose.y_mm
    alpha = wrap_angle(math.atan2(dy, dx) - pose.th_rad)
    fwd = wrap_angle(line_rad)
    back = wrap_angle(line_rad + math.pi)
    off_f = abs(wrap_angle(alpha - fwd))
    off_b = abs(wrap_angle(alpha - back))
    # Hysteresis: keep the sense the robot already faces unless the other is clearly better.
    if off_b + REVERSE_MARGIN_RAD < off_f:
        return Heading(back, off_b, math.hypot(dx, dy))
    return Heading(fwd, off_f, math.hypot(dx, dy))
