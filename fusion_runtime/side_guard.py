"""The guard on the fused command's gentle arcs and straight drives: the body's sides.

The turn guard (:mod:`fusion_runtime.recovery`) checks only tight turns, where the corners
sweep more than the axle moves. A fused command on a wide arc can still bring a side of the
body into a wall corner or a door frame: the paper's obstacle avoidance reads the distances
ahead, and the goal controller steers a point. At 270 mm/s on a 3 m arc the body's right side
can close on a door frame's corner at a few millimetres a cycle while the front discs read
nearly 2 m.

So a forward command that is not a tight turn is checked too: the body driven along the
command's arc for the guards' horizon (:func:`fusion_runtime.recovery.guard_horizon_s`: half a
second on a link that loses no SIP) and its stop at the controller's deceleration must keep the
echoes (the held ones and those remembered from the last seconds) beyond the margin, or, for
an echo already nearer, no nearer than it is now (:func:`fusion_runtime.recovery.clear_along`).
Passing an echo straight alongside keeps its distance, so a straight lane between two door
frames stays open. When the command fails, the nearest rotation rate that passes is taken, in
``STEER_STEP_DEG_S`` steps up to ``STEER_MAX_DEG_S`` either way at the same speed; then the
same at half the speed. When none passes, the command goes out as it is, and the controllers,
the turn guard and the watchdogs deal with what is ahead, as before this guard.

Lengths in mm, speeds in mm/s, rates in deg/s, accelerations in mm/s^2.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fusion_runtime.recovery import GUARD_HORIZON_S, Body, clear_along, is_tight_turn

__all__ = ["path_is_clear", "guard_arc", "STEER_STEP_DEG_S", "STEER_MAX_DEG_S"]

FloatArray = npt.NDArray[np.float64]

STEER_STEP_DEG_S = 5.0  # the rates tried instead, outward from the command's (deg/s) ...
STEER_MAX_DEG_S = 30.0  # ... as far as this either way
_STEP_MM = 20.0  # the body is placed every this much along the arc ...
_STEP_RAD = math.radians(3.0)  # ... and every this much of its turn


def path_is_clear(points: FloatArray, travel_mm: float, turn_rad: float, body: Body) -> bool:
    """True if the body, driven forward ``travel_mm`` along an arc that turns it ``turn_rad``
    (straight when 0; robot frame, x forward, y left), keeps every echo point (shape (n, 2))
    clear as :func:`fusion_runtime.recovery.clear_along` asks."""
    if points.size == 0:
        return True
    reach = math.hypot(max(body.front_mm, body.rear_mm), body.half_width_mm)
    far = reach + body.margin_mm + travel_mm
    near = points[np.einsum("ij,ij->i", points, points) <= far * far]
    if near.size == 0:
        return True
    steps = max(1, math.ceil(travel_mm / _STEP_MM), math.ceil(abs(turn_rad) / _STEP_RAD))
    frac = np.linspace(0.0, 1.0, steps + 1)
    phi = frac * turn_rad
    if abs(turn_rad) < 1e-9:
        ax, ay = frac * travel_mm, np.zeros_like(frac)
    else:
        radius = travel_mm / turn_rad
        ax, ay = radius * np.sin(phi), radius * (1.0 - np.cos(phi))
    return clear_along(near, ax, ay, phi, body)


def _clear(points: FloatArray, vel_mm_s: float, rvel_deg_s: float, body: Body,
           decel_mm_s2: float, horizon_s: float) -> bool:
    """True if the forward command's next ``horizon_s`` and its stop keep the echoes clear."""
    travel = vel_mm_s * horizon_s + vel_mm_s * vel_mm_s / (2.0 * decel_mm_s2)
    # a stop along the same arc: the curvature stays, so the turn grows with the distance
    turn = math.radians(rvel_deg_s) * travel / vel_mm_s
    return path_is_clear(points, travel, turn, body)


def guard_arc(points: FloatArray, vel_mm_s: float, rvel_deg_s: float, body: Body,
              decel_mm_s2: float,
              horizon_s: float = GUARD_HORIZON_S) -> tuple[float, float, str | None]:
    """The command (mm/s, deg/s) to send for the fused (``vel_mm_s``, ``rvel_deg_s``), and a
    note when the guard changed it (see the module). Backing, standing and tight turns go
    out unchanged: they are the turn guard's."""
    if vel_mm_s <= 0.0 or is_tight_turn(vel_mm_s, rvel_deg_s):
        return vel_mm_s, rvel_deg_s, None
    if _clear(points, vel_mm_s, rvel_deg_s, body, decel_mm_s2, horizon_s):
        return vel_mm_s, rvel_deg_s, None
    for vel, note in ((vel_mm_s, "side guard: steered"), (vel_mm_s / 2.0, "side guard: slowed")):
        if note.endswith("slowed") and _clear(points, vel, rvel_deg_s, body, decel_mm_s2, horizon_s):
            return vel, rvel_deg_s, note
        for k in range(1, int(STEER_MAX_DEG_S / STEER_STEP_DEG_S) + 1):
            for side in (1.0, -1.0):
                rvel = rvel_deg_s + side * k * STEER_STEP_DEG_S
                if not is_tight_turn(vel, rvel) and _clear(points, vel, rvel, body,
                                                           decel_mm_s2, horizon_s):
                    return vel, rvel, note
    return vel_mm_s, rvel_deg_s, None
