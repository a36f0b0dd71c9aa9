"""Sonar ranges -> the percept the fuzzy block and the controllers need.

Conventions (robot frame: x forward, y left, angles rad CCW from the heading):
* ``d_min_mm``, ``d_left_mm``, ``d_right_mm``, ``front_left_mm``, ``front_right_mm`` are raw
  sonar ranges (mm from the transducer, what the sensor measures — as the paper's "distance
  measured by the sonars" and Table 3's safety index); least over the configured discs.
* ``obstacle_mm``/``obstacle_bearing_rad`` and the wall/corridor geometry are measured from the
  robot centre (the echo point is transducer position + range along the disc axis).
* A reading ``nan`` means "no fresh reading" and is skipped; ``inf`` or >= ``max_range_mm``
  means "no echo" (far). An aggregate over discs that are all ``nan`` is ``nan``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fusion_runtime.fusion.settings import PerceptionConfig
from p2dx_records import quick_init

__all__ = [
    "WallEstimate",
    "CorridorEstimate",
    "Percept",
    "SonarGeometry",
    "as_pose_tuples",
    "perceive",
    "perception_constants",
]

_INF = math.inf
_NAN = math.nan


@quick_init
@dataclass(frozen=True, slots=True)
class WallEstimate:
    """A straight wall seen by a front/rear pair of side sonars.

    side: +1 left, -1 right. distance_mm: perpendicular distance from the robot centre to the
    wall line. angle_rad: direction of the wall line relative to the heading, in (-pi/2, pi/2];
    positive = the wall turns CCW relative to the heading.
    """

    side: int
    distance_mm: float
    angle_rad: float


@quick_init
@dataclass(frozen=True, slots=True)
class CorridorEstimate:
    """Both walls seen: width (mm), signed offset of the axis (mm, + = axis to the robot's left)
    and the axis direction relative to the heading (rad, mean of the two wall angles)."""

    width_mm: float
    offset_mm: float
    angle_rad: float


@quick_init
@dataclass(frozen=True, slots=True)
class Percept:
    """One cycle's view of the surroundings; see the module docstring for units."""

    d_min_mm: float
    d_left_mm: float
    d_right_mm: float
    front_left_mm: float
    front_right_mm: float
    obstacle_mm: float
    obstacle_bearing_rad: float
    wall_left: WallEstimate | None
    wall_right: WallEstimate | None
    corridor: CorridorEstimate | None
    echoes: tuple[tuple[float, float], ...] = ()  # obstacle-disc echo points, robot frame (mm)


def as_pose_tuples(sonar_poses: Sequence[Any]) -> tuple[tuple[float, float, float], ...]:
    """Normalize sonar poses to ``(x_mm, y_mm, th_deg)`` tuples.

    Accepts 3-sequences or objects with ``x_mm, y_mm, th_deg`` (or ``x, y, th``) attributes.
    """
    out = []
    for p in sonar_poses:
        if hasattr(p, "x_mm"):
            out.append((float(p.x_mm), float(p.y_mm), float(p.th_deg)))
        elif hasattr(p, "th"):
            out.append((float(p.x), float(p.y), float(p.th)))
        else:
            x, y, th = p
            out.append((float(x), float(y), float(th)))
    return tuple(out)


class SonarGeometry:
    """Precomputed per-disc position and axis (cos, sin) for fast echo-point computation."""

    __slots__ = ("x", "y", "c", "s", "n")

    def __init__(self, sonar_poses: Sequence[Any]) -> None:
        poses = as_pose_tuples(sonar_poses)
        self.n = len(poses)
        self.x = tuple(p[0] for p in poses)
        self.y = tuple(p[1] for p in poses)
        self.c = tuple(math.cos(math.radians(p[2])) for p in poses)
        self.s = tuple(math.sin(math.radians(p[2])) for p in poses)

    def point(self, i: int, r: float) -> tuple[float, float]:
        """Echo point of disc ``i`` at range ``r`` mm, robot frame (mm)."""
        return self.x[i] + r * self.c[i], self.y[i] + r * self.s[i]


def _least(ranges: Sequence[float], discs: Sequence[int]) -> float:
    best = _NAN
    for i in discs:
        r = ranges[i]
        if r == r and not r >= best:  # skip nan; first valid value replaces nan
            best = r
    return best


def _wall(
    geo: SonarGeometry, ranges: Sequence[float], pair: tuple[int, int], side: int, max_dist: float,
    max_angle: float,
) -> WallEstimate | None:
    front, rear = pair
    rf, rr = ranges[front], ranges[rear]
    if not (math.isfinite(rf) and math.isfinite(rr)):
        return None
    fx, fy = geo.point(front, rf)
    bx, by = geo.point(rear, rr)
    dx, dy = fx - bx, fy - by
    if dx < 0.0:  # orient the wall direction forward
        dx, dy = -dx, -dy
    norm = math.hypot(dx, dy)
    if norm <= 0.0:
        return None
    dist = abs(bx * dy - by * dx) / norm
    angle = math.atan2(dy, dx)
    # A steep "wall" is two echoes from different surfaces (a door jamb and the room behind
    # it, a corner): not a wall to follow or to centre between.
    if dist > max_dist or abs(angle) > max_angle:
        return None
    return WallEstimate(side, dist, angle)


def perception_constants(geo: SonarGeometry, cfg: PerceptionConfig) -> dict[str, Any]:
    """The geometry and the settings of :func:`perceive` as the C cycle reads them: the discs'
    positions (mm) and axes, the disc numbers, the limits (mm) and angles (rad)."""
    return {
        "disc_x": geo.x, "disc_y": geo.y, "disc_cos": geo.c, "disc_sin": geo.s,
        "d_min_discs": cfg.d_min_discs, "obstacle_discs": cfg.obstacle_discs,
        "left_discs": cfg.left_discs, "right_discs": cfg.right_discs,
        "left_wall_pair": cfg.left_wall_pair, "right_wall_pair": cfg.right_wall_pair,
        "max_range": cfg.max_range_mm, "wall_max_dist": cfg.wall_max_dist_mm,
        "wall_max_angle": math.radians(cfg.wall_max_angle_deg),
        "corridor_max_width": cfg.corridor_max_width_mm,
        "corridor_max_diff": math.radians(cfg.corridor_max_angle_diff_deg),
    }


def perceive(
    ranges_mm: np.ndarray | Sequence[float],
    sonar_poses: SonarGeometry | Sequence[Any],
    cfg: PerceptionConfig,
) -> Percept:
    """Build the percept from one vector of sonar ranges (mm; inf = no echo, nan = not fresh).

    ``sonar_poses``: a prebuilt ``SonarGeometry`` (fast path) or poses accepted by
    ``as_pose_tuples``. ``len(ranges_mm)`` must equal the number of poses, else ValueError.
    """
    geo = sonar_poses if isinstance(sonar_poses, SonarGeometry) else SonarGeometry(sonar_poses)
    rl: list[float] = ranges_mm.tolist() if isinstance(ranges_mm, np.ndarray) else list(ranges_mm)
    if len(rl) != geo.n:
        raise ValueError(f"expected {geo.n} sonar ranges, got {len(rl)}")
    max_r = cfg.max_range_mm
    rl = [_INF if r >= max_r else r for r in rl]

    d_min = _least(rl, cfg.d_min_discs)
    d_left = _least(rl, cfg.left_discs)
    d_right = _least(rl, cfg.right_discs)

    front_left = _NAN
    front_right = _NAN
    obst = _INF
    bearing = 0.0
    seen = False
    echoes: list[tuple[float, float]] = []
    for i in cfg.obstacle_discs:
        r = rl[i]
        if r != r:
            continue
        seen = True
        if geo.s[i] >= 0.0:
            if not r >= front_left:
                front_left = r
        elif not r >= front_right:
            front_right = r
        if r < _INF:
            px, py = geo.point(i, r)
            echoes.append((px, py))
            d = math.hypot(px, py)
            if d < obst:
                obst = d
                bearing = math.atan2(py, px)
    if not seen:
        obst = _NAN

    max_angle = math.radians(cfg.wall_max_angle_deg)
    wl = _wall(geo, rl, cfg.left_wall_pair, 1, cfg.wall_max_dist_mm, max_angle)
    wr = _wall(geo, rl, cfg.right_wall_pair, -1, cfg.wall_max_dist_mm, max_angle)
    corridor = None
    if wl is not None and wr is not None:
        width = wl.distance_mm + wr.distance_mm
        max_diff = math.radians(cfg.corridor_max_angle_diff_deg)
        if width <= cfg.corridor_max_width_mm and abs(wl.angle_rad - wr.angle_rad) <= max_diff:
            corridor = CorridorEstimate(
                width, 0.5 * (wl.distance_mm - wr.distance_mm), 0.5 * (wl.angle_rad + wr.angle_rad)
            )
    return Percept(d_min, d_left, d_right, front_left, front_right, obst, bearing, wl, wr, corridor,
                   tuple(echoes))
