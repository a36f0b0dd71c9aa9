"""Waypoints moved so that the body's rectangle, not only a disc at its axle, keeps clear.

The planner keeps the axle ``robot_radius_mm + margin_mm`` from every solid, a disc. The
Pioneer's body is a rectangle that reaches 301 mm behind its axle and 368 mm to its rear
corners, so at a bend of the route, or on a leg that runs slantwise through a narrow passage,
the rectangle can come much nearer than the disc says: on AMROffice.map the room2 route turns
at a waypoint where the body, on the leg's heading, is 89 mm from a desk while the disc keeps
100 mm.

:func:`fit_body` takes the route's waypoints one by one. A waypoint whose *body score* is below
``trigger_mm`` is moved, within ``reach_mm``, to where the score is highest (up to ``cap_mm``;
among equal scores the nearest to where it was). The score of a waypoint is the least
clearance of the rectangle on the two legs that meet there (placed along each leg on its
heading) and through the turn on the spot between them (in 5 degree steps). The start and the
goal stay where they are, and the first and last ``ends_mm`` of the route are left out of the
score: a dock or a goal beside a wall is where it is. Units: mm, rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from p2dx_maps.world import FloatArray

__all__ = ["BodyBox", "BodyRect", "Solids", "body_along", "fit_body", "turn_clearance"]

#: rad: the step at which a turn on the spot is checked (the rear corner moves 32 mm)
_TURN_STEP_RAD = math.radians(5.0)
#: mm: spacing of the body's placements along a leg while fitting
_LEG_STEP_MM = 40.0
#: mm: a move must raise the score by more than this to be taken
_GAIN_MM = 10.0


class Solids(Protocol):
    """What the body's clearance needs of a map (a World): the rectangle's least distance to
    its solids (mm)."""

    def box_clearance(self, x: float, y: float, theta: float, front: float, rear: float,
                      half_width: float, radius: float = 2000.0,
                      guess_mm: float | None = None) -> float: ...


class BodyBox(Protocol):
    """The body's rectangle about its axle (mm)."""

    @property
    def front_mm(self) -> float: ...

    @property
    def rear_mm(self) -> float: ...

    @property
    def half_width_mm(self) -> float: ...


@dataclass(frozen=True, slots=True)
class BodyRect:
    """The body's rectangle about its axle (mm): ahead of it, behind it, half the width."""

    front_mm: float
    rear_mm: float
    half_width_mm: float


def body_along(points: Sequence[Sequence[float]], solids: Solids, body: BodyBox,
               step_mm: float, cap_mm: float) -> FloatArray:
    """(K, 4): the body placed along each leg of ``points`` (mm) on the leg's heading, at
    most ``step_mm`` apart and at both ends of every leg: x, y (mm), its clearance there (mm,
    at most ``cap_mm``) and how far along the route that is (mm). What following the route
    exactly keeps."""
    rows: list[tuple[float, float, float, float]] = []
    done = 0.0
    for (ax, ay), (bx, by) in zip(points[:-1], points[1:], strict=True):
        length = math.hypot(bx - ax, by - ay)
        heading = math.atan2(by - ay, bx - ax)
        n = max(1, math.ceil(length / step_mm))
        for k in range(n + 1):
            px, py = ax + (bx - ax) * k / n, ay + (by - ay) * k / n
            c = solids.box_clearance(px, py, heading, body.front_mm, body.rear_mm,
                                     body.half_width_mm, cap_mm)
            rows.append((px, py, min(c, cap_mm), done + length * k / n))
        done += length
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def turn_clearance(solids: Solids, body: BodyBox, x: float, y: float, th: float,
                   turn_rad: float, cap_mm: float, floor_mm: float = -math.inf) -> float:
    """Least clearance (mm, at most ``cap_mm``) of the body turning on the spot at (x, y) mm
    from heading ``th`` through ``turn_rad`` (rad, CCW positive), checked every
    ``_TURN_STEP_RAD`` after the start; it stops as soon as a step comes below ``floor_mm``."""
    n = max(1, math.ceil(abs(turn_rad) / _TURN_STEP_RAD))
    least = cap_mm
    for k in range(1, n + 1):
        least = min(least, solids.box_clearance(x, y, th + turn_rad * k / n, body.front_mm,
                                                body.rear_mm, body.half_width_mm, cap_mm))
        if least < floor_mm:
            break
    return least


def _leg(solids: Solids, body: BodyBox, a: tuple[float, float], b: tuple[float, float],
         cap: float, skip_a: float = 0.0, skip_b: float = 0.0) -> float:
    """Least clearance (mm, at most ``cap``) of the body placed along a->b on its heading,
    leaving out the first ``skip_a`` and the last ``skip_b`` mm."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    if length < 1e-6:
        return cap
    along = body_along((a, b), solids, body, _LEG_STEP_MM, cap)
    kept = along[(along[:, 3] >= skip_a) & (along[:, 3] <= length - skip_b), 2]
    return float(kept.min()) if kept.size else cap


def _turn(solids: Solids, body: BodyBox, p: tuple[float, float], h0: float, h1: float,
          cap: float) -> float:
    """Least clearance (mm, at most ``cap``) of the body turning on the spot at ``p`` from
    heading h0 to h1 (rad), the short way, its start included."""
    d = (h1 - h0 + math.pi) % (2.0 * math.pi) - math.pi
    start = solids.box_clearance(p[0], p[1], h0, body.front_mm, body.rear_mm,
                                 body.half_width_mm, cap)
    return min(start, turn_clearance(solids, body, p[0], p[1], h0, d, cap))


def _score(solids: Solids, body: BodyBox, pts: list[tuple[float, float]], i: int,
           p: tuple[float, float], cap: float, ends_mm: float) -> float:
    """The body score (mm) of waypoint ``i`` placed at ``p``: legs in and out, and the turn."""
    a, b = pts[i - 1], pts[i + 1]
    h_in = math.atan2(p[1] - a[1], p[0] - a[0])
    h_out = math.atan2(b[1] - p[1], b[0] - p[0])
    leg_in = _leg(solids, body, a, p, cap, skip_a=ends_mm if i == 1 else 0.0)
    if leg_in <= 0.0:
        return 0.0
    leg_out = _leg(solids, body, p, b, cap, skip_b=ends_mm if i == len(pts) - 2 else 0.0)
    return min(leg_in, leg_out, _turn(solids, body, p, h_in, h_out, cap))


def fit_body(points: FloatArray, solids: Solids, body: BodyBox, *, reach_mm: float = 200.0,
             trigger_mm: float = 150.0, cap_mm: float = 200.0, ends_mm: float = 300.0,
             passes: int = 2) -> FloatArray:
    """``points`` (P, 2) mm with the interior waypoints moved so that the body keeps more
    clearance (the module's docstring). A waypoint is searched on a 50 mm lattice within
    ``reach_mm``, then on 25 mm around the best; ``passes`` sweeps over the route, since a
    moved waypoint changes its neighbours' legs. Returns a new array; ``reach_mm`` <= 0
    returns the points unchanged."""
    pts = [(float(p[0]), float(p[1])) for p in np.asarray(points, dtype=np.float64)]
    if reach_mm <= 0.0 or len(pts) < 3:
        return np.array(pts, dtype=np.float64).reshape(-1, 2)
    for _ in range(passes):
        moved = False
        for i in range(1, len(pts) - 1):
            now = _score(solids, body, pts, i, pts[i], cap_mm, ends_mm)
            if now >= trigger_mm:
                continue
            x0, y0 = pts[i]
            best = (now, 0.0, pts[i])
            for step, span, centre in ((50.0, reach_mm, pts[i]), (25.0, 50.0, None)):
                cx, cy = centre if centre is not None else best[2]
                k = int(span // step)
                for dx in range(-k, k + 1):
                    for dy in range(-k, k + 1):
                        p = (cx + dx * step, cy + dy * step)
                        off = math.hypot(p[0] - x0, p[1] - y0)
                        if off > reach_mm:
                            continue
                        s = _score(solids, body, pts, i, p, cap_mm, ends_mm)
                        if s > best[0] or (s == best[0] and off < best[1]):
                            best = (s, off, p)
            if best[0] > now + _GAIN_MM:
                pts[i] = best[2]
                moved = True
        if not moved:
            break
    return np.array(pts, dtype=np.float64)

