"""Planar poses (x mm, y mm, heading rad) and the one way this project chains them."""

from __future__ import annotations

import math

__all__ = ["Pose", "compose"]

Pose = tuple[float, float, float]


def compose(a: Pose, b: Pose) -> Pose:
    """Pose ``b`` given in the frame of pose ``a``, in ``a``'s parent frame (the heading
    wrapped into [-pi, pi))."""
    c, s = math.cos(a[2]), math.sin(a[2])
    th = (a[2] + b[2] + math.pi) % (2.0 * math.pi) - math.pi
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], th
