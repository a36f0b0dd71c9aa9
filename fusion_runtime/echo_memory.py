"""The sonar echoes of the last few seconds, kept where they were seen.

Sixteen discs with 15 deg beams leave gaps, and the ring reads each disc about every 0.3 s:
an obstacle a disc saw a moment ago may lie between the beams now, or be waiting for its
disc's next reading. A turn checked only against the latest ranges can then sweep the body
into a door corner that every disc saw while the robot came up to it. The memory keeps each
echo as a point in the odometry frame for ``keep_s`` seconds of robot time and gives them
back in the robot frame, the way ARIA's range devices keep a cumulative buffer beside the
current one. Odometry drifts by a few mm over that time; the controller's reset of the
odometry on a reconnect makes every kept point wrong, so the loop clears the memory then.

Points go in a few at a time on every SIP (plain floats into ``array.array`` rings: cheaper than
numpy for five) and come out together, as numpy views of those rings without a copy, only when
a turn is checked. Lengths in mm, angles in rad (CCW
positive), times in s of robot time.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["EchoMemory"]

FloatArray = npt.NDArray[np.float64]


class EchoMemory:
    """A ring of echo points (odometry frame, mm) with the robot time each was seen."""

    def __init__(self, keep_s: float = 3.0, capacity: int = 512) -> None:
        self.keep_s = keep_s
        self._x = array("d", [0.0] * capacity)
        self._y = array("d", [0.0] * capacity)
        self._t = array("d", [-math.inf] * capacity)
        self._next = 0

    def clear(self) -> None:
        """Forget every echo (odometry was reset)."""
        np.frombuffer(self._t)[:] = -math.inf
        self._next = 0

    def add(self, points: Sequence[tuple[float, float]], pose: tuple[float, float, float],
            t: float) -> None:
        """Keep ``points`` ((x, y) in the robot frame at odometry ``pose`` = x mm, y mm,
        heading rad), seen at time ``t``."""
        if not points:
            return
        x0, y0, th = pose
        c, s = math.cos(th), math.sin(th)
        cap = len(self._t)
        k = self._next
        for px, py in points:
            self._x[k] = x0 + c * px - s * py
            self._y[k] = y0 + s * px + c * py
            self._t[k] = t
            k = (k + 1) % cap
        self._next = k

    def points(self, pose: tuple[float, float, float], t: float, max_mm: float) -> FloatArray:
        """The echoes seen within ``keep_s`` before ``t``, in the robot frame at odometry
        ``pose``, those within ``max_mm`` of the axle; shape (n, 2)."""
        keep = np.frombuffer(self._t) >= t - self.keep_s
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        dx = np.frombuffer(self._x)[keep] - x
        dy = np.frombuffer(self._y)[keep] - y
        rx = c * dx + s * dy
        ry = -s * dx + c * dy
        near = rx * rx + ry * ry <= max_mm * max_mm
        return np.column_stack((rx[near], ry[near]))
