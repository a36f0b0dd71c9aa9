"""The brute-force geometry: every query of :class:`~p2dx_maps.world.World` computed over all
segments at once with numpy broadcasting, as the world did before it had a spatial index.

:class:`ReferenceWorld` is a World whose queries take this path. It is the yardstick of the
indexed queries (tests compare the two on many random poses) and the "before" side of the
emulator benchmark. Lengths in mm, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from p2dx_maps.world import FloatArray, World

__all__ = ["ReferenceWorld", "reference_of"]

_PARALLEL_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class ReferenceWorld(World):
    """A World answering every query by brute force over all its segments."""

    _ra: FloatArray = field(init=False, repr=False)
    _re: FloatArray = field(init=False, repr=False)
    _rlen2: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        World.__post_init__(self)
        a = self.segments[:, 0:2].copy()
        e = self.segments[:, 2:4] - a
        object.__setattr__(self, "_ra", a)
        object.__setattr__(self, "_re", e)
        object.__setattr__(self, "_rlen2", np.maximum(np.einsum("ij,ij->i", e, e), 1e-12))

    def near_box(self, xmin: float, ymin: float, xmax: float, ymax: float,
                 unique: bool = True) -> np.ndarray:
        """Every segment (no broad phase)."""
        return np.arange(len(self.segments))

    def raycast_hits(self, origins: FloatArray, directions: FloatArray,
                     max_range: float) -> tuple[FloatArray, FloatArray]:
        """(distance mm, |cos incidence|) per ray, every ray against every segment."""
        th = np.asarray(directions, dtype=np.float64).reshape(-1)
        return self._cast(origins, np.cos(th), np.sin(th), max_range)

    def cast_ray(self, ox: float, oy: float, dx: float, dy: float,
                 max_range: float) -> tuple[float, float]:
        """One ray along the unit vector (dx, dy), against every segment."""
        dist, cos_inc = self._cast(np.array([[ox, oy]]), np.array([dx]), np.array([dy]),
                                   max_range)
        return float(dist[0]), float(cos_inc[0])

    def _cast(self, origins: FloatArray, cos_th: FloatArray, sin_th: FloatArray,
              max_range: float) -> tuple[FloatArray, FloatArray]:
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        m = o.shape[0]
        if len(self.segments) == 0 or m == 0:
            return np.full(m, np.inf), np.zeros(m)
        dx, dy = cos_th[:, None], sin_th[:, None]
        ex, ey = self._re[None, :, 0], self._re[None, :, 1]
        wx = self._ra[None, :, 0] - o[:, 0:1]
        wy = self._ra[None, :, 1] - o[:, 1:2]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / denom
            u = (wx * dy - wy * dx) / denom
        ok = (np.abs(denom) > _PARALLEL_EPS) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
        t = np.where(ok, t, np.inf)
        idx = np.argmin(t, axis=1)
        dist = t[np.arange(m), idx]
        seg_len = np.sqrt(self._rlen2[idx])
        cos_inc = np.abs(denom[np.arange(m), idx]) / seg_len
        hit = dist <= max_range
        return np.where(hit, dist, np.inf), np.where(hit, cos_inc, 0.0)

    def clearance(self, points: FloatArray) -> FloatArray:
        """Nearest-segment distance (K,) mm of each point, over all segments."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(self.segments) == 0:
            return np.full(p.shape[0], np.inf)
        return np.min(self.segment_distances(p), axis=1)

    def collides_circle(self, x: float, y: float, r: float) -> bool:
        """Disc of radius r mm at (x, y) touches a segment: its clearance is below r."""
        return bool(self.clearance(np.array([[x, y]]))[0] < r)

    def nearby(self, x: float, y: float, radius: float) -> np.ndarray:
        """Segments within ``radius`` mm of (x, y), from the distances to all of them."""
        if len(self.segments) == 0:
            return np.zeros(0, dtype=np.intp)
        d = self.segment_distances(np.array([[x, y]]))[0]
        return np.nonzero(d < radius)[0]

    def box_clearance(self, x: float, y: float, theta: float, front: float, rear: float,
                      half_width: float, radius: float = 2000.0,
                      guess_mm: float | None = None) -> float:
        """Body-to-segment least distance (mm) over every segment within reach (``guess_mm``
        is not needed here)."""
        reach = radius + math.hypot(max(front, rear), half_width)
        idx = self.nearby(x, y, reach)
        if len(idx) == 0:
            return math.inf
        if self.collides_box(x, y, theta, front, rear, half_width, candidates=idx):
            return 0.0
        return self.box_distance(x, y, theta, front, rear, half_width, idx)

    def sonar_ranges(self, x: float, y: float, th: float, mounts: list[tuple[float, float, float]],
                     discs: list[int], max_range: float, min_range: float) -> list[float] | None:
        """None: the caller casts each ray with :meth:`cast_ray`, by brute force."""
        return None

    def sonar_caster(self) -> None:
        """None: no grid-walking caster here."""
        return None

    def clearance_search(self) -> None:
        """None: the caller asks :meth:`box_clearance`, by brute force."""
        return None

    def collides_box(self, x: float, y: float, theta: float, front: float, rear: float,
                     half_width: float, candidates: np.ndarray | None = None) -> bool:
        """Slab test of the body against the candidates, or against every segment."""
        if candidates is None:
            candidates = np.arange(len(self.segments))
        return World.collides_box(self, x, y, theta, front, rear, half_width, candidates)


def reference_of(world: World) -> ReferenceWorld:
    """The same world (segments, start, goal, name) answering by brute force."""
    return ReferenceWorld(world.name, world.walls, world.obstacles, world.start, world.goal,
                          world.description)
