"""The odometry motion model (Probabilistic Robotics, table 5.6): the motion between two
odometry poses as a turn, a straight line and a turn, each perturbed in proportion to the
motion, applied to every particle.

Poses are (x mm, y mm, heading rad); particle arrays are (N, 3) of the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MotionNoise", "OdometryDelta", "odometry_delta", "sample_motion", "wrap"]

FloatArray = NDArray[np.float64]
Pose = tuple[float, float, float]

# below this translation (mm) the direction of travel is not defined: all of it is a turn
_STILL_MM = 1.0


def wrap(angle: FloatArray | float) -> FloatArray | float:
    """Angle(s) (rad) wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi  # type: ignore[operator]


@dataclass(frozen=True, slots=True)
class MotionNoise:
    """The noise of each part of the motion, as standard deviations growing with the motion
    (amcl's odom_alpha1..4 in this linear form):

    - ``rot_rot``: rad of turn error per rad turned;
    - ``rot_trans``: rad of turn error per mm driven;
    - ``trans_trans``: mm of travel error per mm driven;
    - ``trans_rot``: mm of travel error per rad turned.
    """

    rot_rot: float = 0.05
    rot_trans: float = 0.0001
    trans_trans: float = 0.05
    trans_rot: float = 20.0


@dataclass(frozen=True, slots=True)
class OdometryDelta:
    """The motion between two odometry poses: turn ``rot1`` (rad), drive ``trans`` (mm),
    turn ``rot2`` (rad)."""

    rot1: float
    trans: float
    rot2: float

    @property
    def turned_rad(self) -> float:
        """The whole turn (rad, unsigned parts added)."""
        return abs(self.rot1) + abs(self.rot2)


def odometry_delta(before: Pose, after: Pose) -> OdometryDelta:
    """The motion from odometry pose ``before`` to ``after`` (mm, mm, rad)."""
    dx, dy = after[0] - before[0], after[1] - before[1]
    trans = math.hypot(dx, dy)
    dth = float(wrap(after[2] - before[2]))
    if trans < _STILL_MM:
        return OdometryDelta(0.0, trans, dth)
    rot1 = float(wrap(math.atan2(dy, dx) - before[2]))
    # driving backwards: a small turn and a negative translation, not a half turn twice
    if abs(rot1) > 0.5 * math.pi:
        rot1 = float(wrap(rot1 + math.pi))
        trans = -trans
    return OdometryDelta(rot1, trans, float(wrap(dth - rot1)))


def sample_motion(poses: FloatArray, delta: OdometryDelta, noise: MotionNoise,
                  rng: np.random.Generator) -> FloatArray:
    """Each particle (N, 3) moved by ``delta`` with its own draw of the noise; a new array."""
    n = len(poses)
    t = abs(delta.trans)
    s_rot1 = noise.rot_rot * abs(delta.rot1) + noise.rot_trans * t
    s_trans = noise.trans_trans * t + noise.trans_rot * delta.turned_rad
    s_rot2 = noise.rot_rot * abs(delta.rot2) + noise.rot_trans * t
    # one draw for the three parts (rows rot1, trans, rot2): few numpy calls per update
    part = rng.standard_normal((3, n))
    part *= np.array([[s_rot1], [s_trans], [s_rot2]])
    part += np.array([[delta.rot1], [delta.trans], [delta.rot2]])
    out = np.empty_like(poses)
    heading = part[0]
    heading += poses[:, 2]
    out[:, 0] = poses[:, 0] + part[1] * np.cos(heading)
    out[:, 1] = poses[:, 1] + part[1] * np.sin(heading)
    heading += part[2]
    out[:, 2] = wrap(heading)
    return out
