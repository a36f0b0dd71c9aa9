"""The emulated 2-D world: solid line segments (walls and obstacles) in mm, with vectorised
ray casting, clearance queries and footprint collision tests (numpy broadcasting over all
segments). World frame: x/y in mm, heading in rad counter-clockwise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["World", "Place", "box_segments", "FloatArray"]

_PARALLEL_EPS = 1e-12


def _as_segments(array: object, what: str) -> FloatArray:
    out = np.asarray(array, dtype=np.float64)
    if out.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 4:
        raise ValueError(f"{what} must have shape (N, 4) [x1, y1, x2, y2] mm, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{what} contains non-finite coordinates")
    return np.ascontiguousarray(out)


def box_segments(cx: float, cy: float, size_x: float, size_y: float,
                 theta_rad: float = 0.0) -> FloatArray:
    """The 4 edges (4, 4) of a rectangle centred at (cx, cy) mm, sides size_x/size_y mm,
    rotated by theta_rad CCW."""
    hx, hy = size_x / 2.0, size_y / 2.0
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    pts = [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners]
    return np.array([[*pts[i], *pts[(i + 1) % 4]] for i in range(4)], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Place:
    """A named place of a map (an ARIA cairn): kind ("Goal", "GoalWithHeading", "Dock",
    "RobotHome"), name (the cairn's label, may be empty), x_mm, y_mm, th_deg (heading)."""

    kind: str
    name: str
    x_mm: float
    y_mm: float
    th_deg: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """A world of solid segments.

    walls: (N, 4) mm building structure; obstacles: (K, 4) mm boxes/furniture as segments;
    segments = walls followed by obstacles. start = (x mm, y mm, heading rad);
    goal = (x mm, y mm) or None; bounds = (xmin, ymin, xmax, ymax) mm over everything;
    places = the named goals, docks and homes of the map file, in file order; forbidden =
    (F, 4) mm lines the robot must not cross (ARIA ForbiddenLine cairns): not solid, so the
    emulator ignores them, but a route planner keeps clear of them.
    """

    name: str
    walls: FloatArray
    obstacles: FloatArray
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: tuple[float, float] | None = None
    description: str = ""
    places: tuple[Place, ...] = ()
    forbidden: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    segments: FloatArray = field(init=False, repr=False)
    bounds: tuple[float, float, float, float] = field(init=False)
    _a: FloatArray = field(init=False, repr=False)
    _e: FloatArray = field(init=False, repr=False)
    _len2: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        walls = _as_segments(self.walls, "walls")
        obstacles = _as_segments(self.obstacles, "obstacles")
        segments = np.concatenate([walls, obstacles], axis=0)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "forbidden", _as_segments(self.forbidden, "forbidden"))
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        if self.goal is not None:
            object.__setattr__(self, "goal", (float(self.goal[0]), float(self.goal[1])))
        xs = [self.start[0]] + ([self.goal[0]] if self.goal else [])
        ys = [self.start[1]] + ([self.goal[1]] if self.goal else [])
        if len(segments):
            xs += [float(segments[:, [0, 2]].min()), float(segments[:, [0, 2]].max())]
            ys += [float(segments[:, [1, 3]].min()), float(segments[:, [1, 3]].max())]
        object.__setattr__(self, "bounds", (min(xs), min(ys), max(xs), max(ys)))
        a = segments[:, 0:2].copy()
        e = segments[:, 2:4] - a
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_e", e)
        object.__setattr__(self, "_len2", np.maximum(np.einsum("ij,ij->i", e, e), 1e-12))

    def with_obstacles(self, include: bool) -> World:
        """This world, or a copy without obstacles (building structure only)."""
        if include:
            return self
        return World(self.name, self.walls, np.zeros((0, 4)), self.start, self.goal,
                     self.description, self.places, self.forbidden)

    # ----------------------------------------------------------------- ray casting
    def raycast_hits(self, origins: FloatArray, directions: FloatArray,
                     max_range: float) -> tuple[FloatArray, FloatArray]:
        """Cast M rays; returns (distance mm, |cos incidence|) per ray.

        origins (M, 2) mm, directions (M,) rad. distance = inf when nothing is hit within
        max_range mm; |cos incidence| is the cosine of the angle between the ray and the hit
        segment's normal (1 = perpendicular hit), 0 for misses.
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        th = np.asarray(directions, dtype=np.float64).reshape(-1)
        m = o.shape[0]
        if len(self.segments) == 0 or m == 0:
            return np.full(m, np.inf), np.zeros(m)
        dx, dy = np.cos(th)[:, None], np.sin(th)[:, None]
        ex, ey = self._e[None, :, 0], self._e[None, :, 1]
        wx = self._a[None, :, 0] - o[:, 0:1]
        wy = self._a[None, :, 1] - o[:, 1:2]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / denom
            u = (wx * dy - wy * dx) / denom
        ok = (np.abs(denom) > _PARALLEL_EPS) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
        t = np.where(ok, t, np.inf)
        idx = np.argmin(t, axis=1)
        dist = t[np.arange(m), idx]
        seg_len = np.sqrt(self._len2[idx])
        cos_inc = np.abs(denom[np.arange(m), idx]) / seg_len
        hit = dist <= max_range
        return np.where(hit, dist, np.inf), np.where(hit, cos_inc, 0.0)

    def raycast(self, origins: FloatArray, directions: FloatArray,
                max_range: float) -> FloatArray:
        """Distance (M,) mm along each ray to the first solid segment; inf if none within
        max_range mm. origins (M, 2) mm, directions (M,) rad."""
        return self.raycast_hits(origins, directions, max_range)[0]

    # ------------------------------------------------------------------ clearance
    def clearance(self, points: FloatArray) -> FloatArray:
        """Distance (K,) mm from each point (K, 2) mm to the nearest segment (inf if none)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(self.segments) == 0:
            return np.full(p.shape[0], np.inf)
        return np.min(self.segment_distances(p), axis=1)

    def collides_circle(self, x: float, y: float, r: float) -> bool:
        """True if a disc of radius r mm centred at (x, y) mm touches any segment."""
        return bool(self.clearance(np.array([[x, y]]))[0] < r)

    def nearby(self, x: float, y: float, radius: float) -> np.ndarray:
        """Indices of the segments passing within ``radius`` mm of (x, y) (a broad phase)."""
        if len(self.segments) == 0:
            return np.zeros(0, dtype=np.intp)
        d = self.segment_distances(np.array([[x, y]]))[0]
        return np.nonzero(d < radius)[0]

    def segment_distances(self, points: FloatArray) -> FloatArray:
        """Distance (mm) from each point (K, 2) to each segment: shape (K, N)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        wx = p[:, 0:1] - self._a[None, :, 0]
        wy = p[:, 1:2] - self._a[None, :, 1]
        ex, ey = self._e[None, :, 0], self._e[None, :, 1]
        t = np.clip((wx * ex + wy * ey) / self._len2[None, :], 0.0, 1.0)
        qx, qy = wx - t * ex, wy - t * ey
        return np.sqrt(qx * qx + qy * qy)

    def box_clearance(self, x: float, y: float, theta: float, front: float, rear: float,
                      half_width: float, radius: float = 2000.0) -> float:
        """Least distance (mm) from the rectangle [-rear, front] x [-half_width, half_width]
        (body frame) at pose (x, y mm, theta rad) to any segment; 0 when they touch.

        Only segments within ``radius`` mm of (x, y) plus the body's half diagonal are looked
        at; ``inf`` when there is none. For a segment and a convex body that do not meet, the
        least distance is reached at an endpoint of the segment or at a corner of the body.
        """
        reach = radius + math.hypot(max(front, rear), half_width)
        idx = self.nearby(x, y, reach)
        if len(idx) == 0:
            return math.inf
        if self.collides_box(x, y, theta, front, rear, half_width, candidates=idx):
            return 0.0
        c, s = math.cos(theta), math.sin(theta)
        a = self._a[idx] - (x, y)
        b = a + self._e[idx]
        # segment endpoints in the body frame -> distance to the axis-aligned body
        ends = np.concatenate([a, b])
        bx = c * ends[:, 0] + s * ends[:, 1]
        by = -s * ends[:, 0] + c * ends[:, 1]
        dx = np.maximum(np.maximum(-rear - bx, bx - front), 0.0)
        dy = np.maximum(np.abs(by) - half_width, 0.0)
        d_ends = float(np.min(np.hypot(dx, dy)))
        # body corners in the world frame -> distance to the segments
        corners = np.array([(front, half_width), (front, -half_width),
                            (-rear, -half_width), (-rear, half_width)])
        wx = x + c * corners[:, 0] - s * corners[:, 1]
        wy = y + s * corners[:, 0] + c * corners[:, 1]
        d_corners = float(np.min(self.segment_distances(np.column_stack([wx, wy]))[:, idx]))
        return min(d_ends, d_corners)

    def collides_box(self, x: float, y: float, theta: float, front: float, rear: float,
                     half_width: float, candidates: np.ndarray | None = None) -> bool:
        """True if the rectangle [-rear, front] x [-half_width, half_width] (mm, body frame)
        placed at pose (x, y mm, theta rad) intersects any segment (slab clipping test).
        ``candidates``: indices from :meth:`nearby` to test instead of every segment."""
        if len(self.segments) == 0:
            return False
        a = self._a if candidates is None else self._a[candidates]
        e = self._e if candidates is None else self._e[candidates]
        if len(a) == 0:
            return False
        c, s = math.cos(theta), math.sin(theta)
        ax = a[:, 0] - x
        ay = a[:, 1] - y
        px = c * ax + s * ay
        py = -s * ax + c * ay
        ex = c * e[:, 0] + s * e[:, 1]
        ey = -s * e[:, 0] + c * e[:, 1]
        t0 = np.zeros(len(px))
        t1 = np.ones(len(px))
        for p, d, lo, hi in ((px, ex, -rear, front), (py, ey, -half_width, half_width)):
            flat = np.abs(d) < _PARALLEL_EPS
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (lo - p) / d
                tb = (hi - p) / d
            tmin = np.where(flat, -np.inf, np.minimum(ta, tb))
            tmax = np.where(flat, np.inf, np.maximum(ta, tb))
            outside = flat & ((p < lo) | (p > hi))
            t0 = np.maximum(t0, tmin)
            t1 = np.where(outside, -1.0, np.minimum(t1, tmax))
        return bool(np.any(t0 <= t1))
