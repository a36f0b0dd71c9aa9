"""The emulated 2-D world: solid line segments (walls and obstacles) in mm, with ray casting,
clearance queries and footprint collision tests. Every query looks only at the segments a
:class:`~p2dx_maps.segment_grid.SegmentGrid` lists near it (rays walk the grid cell by cell and
stop at the first cell that holds a hit), so a map of 90,000 segments costs about what a room
does. The answers are those of the brute-force forms over all segments
(:mod:`p2dx_maps.world_reference`): the same formulas run on the candidates, and the candidates
always include every segment that can decide the answer (rays, collisions and point distances
agree bit for bit; the body clearance to the last bit of a hypot).
World frame: x/y in mm, heading in rad counter-clockwise."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from p2dx_maps.segment_grid import MARGIN_MM, SegmentGrid
from p2dx_records.accel import load

if TYPE_CHECKING:
    from p2dx_maps._raycast import RayGrid

# the ray walk and the body clearance in C (p2dx_maps/_raycast.c), built by the install when a
# compiler is there; without it, or with P2DX_PURE_PYTHON=1 (or P2DX_PYTHON_RAYS=1), the Python
# walk and search below answer
RAYCAST = load("p2dx_maps._raycast", alias="P2DX_PYTHON_RAYS")
_NativeRayGrid: type[RayGrid] | None = (
    RAYCAST.module.RayGrid if RAYCAST.module is not None else None)

FloatArray = NDArray[np.float64]

__all__ = ["World", "Place", "box_segments", "segment_samples", "FloatArray", "RAYCAST"]

_PARALLEL_EPS = 1e-12
_SMALL_WORLD = 64  # segments up to which distance queries skip the grid
_FEW = 24  # up to this many candidates, a plain loop beats numpy's per-call overhead
_CellSegments = list[tuple[int, float, float, float, float]]  # (index, ax, ay, ex, ey) mm
_SegmentTuple = tuple[float, float, float, float, float]  # (ax, ay, ex, ey, len2) mm, mm^2


@dataclass(slots=True)
class _Tables:
    """What the queries build on first use: the grid, each walked cell's segments as Python
    floats, every segment's (ax, ay, ex, ey, len2), and the index list of a small world."""

    grid: SegmentGrid | None = None
    cells: dict[int, _CellSegments] = field(default_factory=dict)
    len2: list[float] = field(default_factory=list)
    tuples: list[_SegmentTuple] | None = None
    every: np.ndarray | None = None
    native: RayGrid | None = None  # the grid's tables in C, when the extension is built
    prepared: bool = False  # World.prepare() ran: every table above is built


def _as_segments(array: object, what: str) -> FloatArray:
    out = np.asarray(array, dtype=np.float64)
    if out.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 4:
        raise ValueError(f"{what} must have shape (N, 4) [x1, y1, x2, y2] mm, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{what} contains non-finite coordinates")
    return np.ascontiguousarray(out)


def segment_samples(segments: FloatArray, spacing_mm: float) -> tuple[FloatArray, FloatArray]:
    """Points (xs, ys) mm along every segment (N, 4) mm, both ends included, no more than
    ``spacing_mm`` apart: what a grid marks as solid when it rasterises lines."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    if len(seg) == 0:
        return np.zeros(0), np.zeros(0)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    counts = np.maximum(2, np.ceil(length / spacing_mm).astype(np.int64) + 1)
    which = np.repeat(np.arange(len(seg)), counts)
    # the k-th sample of a segment of n samples sits at k / (n - 1) along it
    first = np.cumsum(counts) - counts
    k = np.arange(int(counts.sum())) - np.repeat(first, counts)
    frac = k / (counts[which] - 1)
    xs = seg[which, 0] + frac * (seg[which, 2] - seg[which, 0])
    ys = seg[which, 1] + frac * (seg[which, 3] - seg[which, 1])
    return xs, ys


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
    _tables: _Tables = field(init=False, repr=False)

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
        object.__setattr__(self, "_tables", _Tables())

    # ----------------------------------------------------------------- the index
    @property
    def grid(self) -> SegmentGrid:
        """The segment buckets behind every query (built on first use)."""
        tables = self._tables
        if tables.grid is None:
            grid = tables.grid = SegmentGrid(self.segments)
            tables.len2 = self._len2.tolist()
            if _NativeRayGrid is not None:
                a, e = self._a, self._e
                tables.native = _NativeRayGrid(
                    grid.x0, grid.y0, grid.x1, grid.y1, grid.cell_mm, grid.ncols, grid.nrows,
                    MARGIN_MM, _PARALLEL_EPS, np.ascontiguousarray(grid.starts, dtype=np.intp),
                    np.ascontiguousarray(grid.order, dtype=np.intp),
                    np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
                    np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1]),
                    np.ascontiguousarray(self._len2))
        return tables.grid

    def _native(self) -> RayGrid | None:
        """The grid's tables in C (built with the index on first use), or None without the
        extension or with P2DX_PURE_PYTHON=1."""
        if self._tables.grid is None:
            self.grid  # noqa: B018 - builds the index, and its C tables with it
        return self._tables.native

    def prepare(self) -> World:
        """Build the index and the per-segment tables now rather than on the first query
        (a large map takes a fraction of a second); returns the world."""
        if self._tables.prepared:
            return self
        self._segment_tuples()
        for key in np.nonzero(np.diff(self.grid.starts))[0].tolist():
            self._cell_segments(key)
        self._tables.prepared = True
        return self

    def _cell_segments(self, key: int) -> _CellSegments:
        """The segments of one grid cell as Python floats, for the ray walk (cached)."""
        cells = self._tables.cells
        out = cells.get(key)
        if out is None:
            idx = self.grid.cell(key)
            out = list(zip(idx.tolist(), self._a[idx, 0].tolist(), self._a[idx, 1].tolist(),
                           self._e[idx, 0].tolist(), self._e[idx, 1].tolist(), strict=True))
            cells[key] = out
        return out

    def near_box(self, xmin: float, ymin: float, xmax: float, ymax: float,
                 unique: bool = True) -> np.ndarray:
        """Ascending indices of candidate segments for the box (mm): a superset of the
        segments that meet it (a broad phase); ``unique`` False allows repeats in any order.
        A small world lists all its segments: that costs less than asking the grid."""
        if len(self.segments) <= _SMALL_WORLD:
            if self._tables.every is None:
                self._tables.every = np.arange(len(self.segments))
            return self._tables.every
        return self.grid.in_box(xmin, ymin, xmax, ymax, unique)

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
        dist = np.empty(m)
        cos_inc = np.empty(m)
        cast = self.cast_ray
        for k, (ox, oy, dx, dy) in enumerate(zip(o[:, 0].tolist(), o[:, 1].tolist(),
                                                 np.cos(th).tolist(), np.sin(th).tolist(),
                                                 strict=True)):
            dist[k], cos_inc[k] = cast(ox, oy, dx, dy, max_range)
        return dist, cos_inc

    def cast_ray(self, ox: float, oy: float, dx: float, dy: float,
                 max_range: float) -> tuple[float, float]:
        """One ray from (ox, oy) mm along the unit vector (dx, dy): (distance mm, |cos
        incidence|) as :meth:`raycast_hits` gives them; (inf, 0) when nothing is hit within
        max_range mm. On equal distances the segment listed first wins. The walk runs in C
        when the extension is built (:meth:`cast_ray_python` is the same walk in Python)."""
        native = self._native()
        if native is not None:
            return native.cast(ox, oy, dx, dy, max_range)
        return self.cast_ray_python(ox, oy, dx, dy, max_range)

    def sonar_ranges(self, x: float, y: float, th: float, mounts: list[tuple[float, float, float]],
                     discs: list[int], max_range: float, min_range: float) -> list[float] | None:
        """Ideal sonar readings (mm) of ``discs`` with the robot at (x mm, y mm, th rad): one
        ray along each disc's axis (``mounts[d]`` = its x mm, y mm, heading rad in the robot
        frame), a miss read as ``max_range``, a hit clamped to [min_range, max_range]. In C,
        the same bits as casting the rays one by one with :meth:`cast_ray`; None without the
        extension (or with P2DX_PURE_PYTHON=1), for the caller to cast them itself."""
        native = self._native()
        if native is None:
            return None
        return native.sonar(x, y, th, mounts, discs, max_range, min_range)

    def sonar_caster(self) -> Callable[..., list[float]] | None:
        """The C caster behind :meth:`sonar_ranges` (the same arguments, the same answers),
        for a caller that fires many times in a row; None without the extension."""
        native = self._native()
        return None if native is None else native.sonar

    def clearance_search(self) -> Callable[..., float] | None:
        """The C search behind :meth:`box_clearance`, for a caller that asks many times:
        ``search(x, y, theta, front, rear, half_width, half_diag, reach)`` with ``half_diag``
        the rectangle's half diagonal and ``reach`` the search radius plus it (mm); None
        without the extension."""
        native = self._native()
        return None if native is None else native.clearance

    def cast_ray_python(self, ox: float, oy: float, dx: float, dy: float,
                        max_range: float) -> tuple[float, float]:
        """:meth:`cast_ray` walked in Python: the grid's cells in the ray's order (Amanatides
        and Woo), each cell's segments tested, until a hit nearer than the cell's far side."""
        grid = self.grid
        cells = self._tables.cells
        best, best_i, best_den = math.inf, -1, 0.0
        walk = grid.ray_walk(ox, oy, dx, dy, max_range)
        if walk is None:
            return math.inf, 0.0
        col, row, next_x, next_y, delta_x, delta_y, t_end = walk
        step_c = 1 if dx > 0.0 else -1
        step_r = 1 if dy > 0.0 else -1
        ncols, nrows = grid.ncols, grid.nrows
        while True:
            key = row * ncols + col
            segs = cells.get(key)
            if segs is None:
                segs = self._cell_segments(key)
            for i, ax, ay, ex, ey in segs:
                den = dx * ey - dy * ex
                if not abs(den) > _PARALLEL_EPS:
                    continue
                wx = ax - ox
                wy = ay - oy
                t = (wx * ey - wy * ex) / den
                if t < 0.0 or t > best or (t == best and i > best_i):
                    continue
                u = (wx * dy - wy * dx) / den
                if 0.0 <= u <= 1.0:
                    best, best_i, best_den = t, i, den
            leave = next_x if next_x < next_y else next_y
            # every hit nearer than this cell's far side lies in a cell already walked
            if best < leave - MARGIN_MM or leave >= t_end:
                break
            if next_x < next_y:
                col += step_c
                next_x += delta_x
                if not 0 <= col < ncols:
                    break
            else:
                row += step_r
                next_y += delta_y
                if not 0 <= row < nrows:
                    break
        if best <= max_range:
            return best, abs(best_den) / math.sqrt(self._tables.len2[best_i])
        return math.inf, 0.0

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
        if len(self.segments) <= _SMALL_WORLD:  # one numpy pass over every pair
            return np.min(self.distances_to(p, None), axis=1)
        return np.array([self._nearest(x, y) for x, y in p.tolist()], dtype=np.float64)

    def _nearest(self, x: float, y: float) -> float:
        """Distance (mm) from (x, y) to the nearest segment, searching ever wider squares: a
        segment within r of the point has a point inside the square of half-side r."""
        grid = self.grid
        r = 2.0 * grid.cell_mm
        while True:
            box = (x - r, y - r, x + r, y + r)
            everything = grid.covers_all(*box)
            idx = np.arange(len(self.segments)) if everything else grid.in_box(*box)
            if len(idx):
                d = float(self.distances_to(np.array([[x, y]]), idx).min())
                if d <= r or everything:
                    return d
            r *= 3.0

    def collides_circle(self, x: float, y: float, r: float) -> bool:
        """True if a disc of radius r mm centred at (x, y) mm touches any segment."""
        idx = self.near_box(x - r, y - r, x + r, y + r)
        return bool(len(idx) and self.distances_to(np.array([[x, y]]), idx).min() < r)

    def nearby(self, x: float, y: float, radius: float) -> np.ndarray:
        """Ascending indices of the segments passing within ``radius`` mm of (x, y)."""
        return self._within(x, y, radius)[0]

    def _within(self, x: float, y: float, radius: float,
                unique: bool = True) -> tuple[np.ndarray, FloatArray]:
        """(ascending indices, distances mm) of the segments within ``radius`` mm of (x, y);
        ``unique`` False: any order, repeats allowed."""
        if len(self.segments) == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0)
        idx = self.near_box(x - radius, y - radius, x + radius, y + radius, unique)
        if len(idx) == 0:
            return idx, np.zeros(0)
        if len(idx) <= _SMALL_WORLD:
            d = np.array(self._point_distances_few(x, y, idx))
        else:
            d = self.distances_to(np.array([[x, y]]), idx)[0]
        inside = d < radius
        return idx[inside], d[inside]

    def segment_distances(self, points: FloatArray) -> FloatArray:
        """Distance (mm) from each point (K, 2) to each segment: shape (K, N)."""
        return self.distances_to(points, None)

    def distances_to(self, points: FloatArray, idx: np.ndarray | None) -> FloatArray:
        """Distance (mm) from each point (K, 2) to the segments ``idx`` (all when None):
        shape (K, len(idx)); column j is column idx[j] of :meth:`segment_distances`."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        a = self._a if idx is None else self._a[idx]
        e = self._e if idx is None else self._e[idx]
        len2 = self._len2 if idx is None else self._len2[idx]
        wx = p[:, 0:1] - a[None, :, 0]
        wy = p[:, 1:2] - a[None, :, 1]
        ex, ey = e[None, :, 0], e[None, :, 1]
        t = np.clip((wx * ex + wy * ey) / len2[None, :], 0.0, 1.0)
        qx, qy = wx - t * ex, wy - t * ey
        return np.sqrt(qx * qx + qy * qy)

    def box_clearance(self, x: float, y: float, theta: float, front: float, rear: float,
                      half_width: float, radius: float = 2000.0,
                      guess_mm: float | None = None) -> float:
        """Least distance (mm) from the rectangle [-rear, front] x [-half_width, half_width]
        (body frame) at pose (x, y mm, theta rad) to any segment; 0 when they touch.

        Only segments within ``radius`` mm of (x, y) plus the body's half diagonal are looked
        at; ``inf`` when there is none. The search runs in C over the grid's cells, ring by
        ring, when the extension is built; :meth:`box_clearance_python` is the same query in
        Python, and the two agree to within rounding (C's hypot against math.hypot).
        ``guess_mm`` only sizes the Python search's first ring."""
        native = self._native()
        if native is not None:
            half_diag = math.hypot(max(front, rear), half_width)
            return native.clearance(x, y, theta, front, rear, half_width, half_diag,
                                    radius + half_diag)
        return self.box_clearance_python(x, y, theta, front, rear, half_width, radius, guess_mm)

    def box_clearance_python(self, x: float, y: float, theta: float, front: float, rear: float,
                             half_width: float, radius: float = 2000.0,
                             guess_mm: float | None = None) -> float:
        """:meth:`box_clearance` in Python and numpy. For a segment and a convex body that do
        not meet, the least distance is reached at an endpoint of the segment or at a corner
        of the body.
        The search widens from the body outwards (doubling the ring): once the least distance
        found is below what any segment outside the ring could reach, it is the answer.
        ``guess_mm``, an upper bound of the answer (e.g. the clearance a moment ago plus how
        far the body moved since), sizes the first ring so that one ring is enough; the answer
        does not depend on it, only the work does.
        """
        half_diag = math.hypot(max(front, rear), half_width)
        reach = radius + half_diag
        first = half_diag + self.grid.cell_mm
        if guess_mm is not None and math.isfinite(guess_mm):
            first = max(first, half_diag + guess_mm + 2.0 * MARGIN_MM)
        first = min(reach, first)
        r = first
        while True:
            idx, d_centre = self._within(x, y, r, unique=False)
            if len(idx) == 0:
                if r == reach:
                    return math.inf
                r = min(reach, half_diag + 2.0 * (r - half_diag))
                continue
            if r == first:
                # a segment that meets the body passes within half_diag of (x, y)
                touching = idx[d_centre <= half_diag + MARGIN_MM]
                if len(touching) and self.collides_box(x, y, theta, front, rear, half_width,
                                                       candidates=touching):
                    return 0.0
            # the body is at least d_centre - half_diag from a segment: after the segment
            # nearest (x, y), only those that could still come closer are measured
            nearest = idx[int(np.argmin(d_centre))]
            bound = self.box_distance(x, y, theta, front, rear, half_width, np.array([nearest]))
            keep = idx[d_centre - half_diag <= bound + MARGIN_MM]
            d = self.box_distance(x, y, theta, front, rear, half_width, keep)
            # a segment farther than r from (x, y) is farther than r - half_diag from the body
            if r == reach or d < r - half_diag - MARGIN_MM:
                return d
            r = min(reach, half_diag + 2.0 * (r - half_diag))

    def box_distance(self, x: float, y: float, theta: float, front: float, rear: float,
                      half_width: float, idx: np.ndarray) -> float:
        """Least distance (mm) between the body [-rear, front] x [-half_width, half_width] at
        pose (x, y mm, theta rad) and the segments ``idx``, assuming none of them meets it."""
        if len(idx) <= _FEW:
            return self._box_distance_few(x, y, theta, front, rear, half_width, idx)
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
        d_corners = float(np.min(self.distances_to(np.column_stack([wx, wy]), idx)))
        return min(d_ends, d_corners)

    def collides_box(self, x: float, y: float, theta: float, front: float, rear: float,
                     half_width: float, candidates: np.ndarray | None = None) -> bool:
        """True if the rectangle [-rear, front] x [-half_width, half_width] (mm, body frame)
        placed at pose (x, y mm, theta rad) intersects any segment (slab clipping test).
        ``candidates``: indices (e.g. from :meth:`nearby`) to test instead of the segments the
        grid lists around the body."""
        if len(self.segments) == 0:
            return False
        if candidates is None:
            hd = math.hypot(max(front, rear), half_width)
            candidates = self.near_box(x - hd, y - hd, x + hd, y + hd)
        if len(candidates) <= _FEW:
            return self._collides_box_few(x, y, theta, front, rear, half_width, candidates)
        a = self._a[candidates]
        e = self._e[candidates]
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

    def _collides_box_few(self, x: float, y: float, theta: float, front: float, rear: float,
                          half_width: float, candidates: np.ndarray) -> bool:
        """:meth:`collides_box` for a handful of candidates, one segment at a time (the same
        slab clipping, stopping at the first segment that meets the body)."""
        ends = self._segment_tuples()
        c, s = math.cos(theta), math.sin(theta)
        for i in np.asarray(candidates).tolist():
            ax0, ay0, ex0, ey0, _ = ends[i]
            ax, ay = ax0 - x, ay0 - y
            t0, t1 = 0.0, 1.0
            for p, d, lo, hi in ((c * ax + s * ay, c * ex0 + s * ey0, -rear, front),
                                 (-s * ax + c * ay, -s * ex0 + c * ey0, -half_width,
                                  half_width)):
                if abs(d) < _PARALLEL_EPS:
                    if p < lo or p > hi:
                        t1 = -1.0
                    continue
                ta, tb = (lo - p) / d, (hi - p) / d
                t0 = max(t0, min(ta, tb))
                t1 = min(t1, max(ta, tb))
            if t0 <= t1:
                return True
        return False

    def _segment_tuples(self) -> list[_SegmentTuple]:
        """(ax, ay, ex, ey, len2) of every segment as Python floats (built on first use)."""
        out = self._tables.tuples
        if out is None:
            out = [(ax, ay, ex, ey, n2) for (ax, ay), (ex, ey), n2
                   in zip(self._a.tolist(), self._e.tolist(), self._len2.tolist(), strict=True)]
            self._tables.tuples = out
        return out

    def _point_distances_few(self, x: float, y: float, idx: np.ndarray) -> list[float]:
        """:meth:`distances_to` of one point (mm) for a handful of segments (same formula)."""
        tuples = self._segment_tuples()
        out = []
        for i in idx.tolist():
            ax, ay, ex, ey, len2 = tuples[i]
            rx, ry = x - ax, y - ay
            t = (rx * ex + ry * ey) / len2
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            gx, gy = rx - t * ex, ry - t * ey
            out.append(math.sqrt(gx * gx + gy * gy))
        return out

    def _box_distance_few(self, x: float, y: float, theta: float, front: float, rear: float,
                          half_width: float, idx: np.ndarray) -> float:
        """:meth:`box_distance` for a handful of segments, one at a time (same formulas)."""
        c, s = math.cos(theta), math.sin(theta)
        corners = [(x + c * u - s * v, y + s * u + c * v)
                   for u, v in ((front, half_width), (front, -half_width),
                                (-rear, -half_width), (-rear, half_width))]
        tuples = self._segment_tuples()
        best = math.inf
        for i in idx.tolist():
            ax, ay, ex, ey, len2 = tuples[i]
            px, py = ax - x, ay - y
            # the segment's ends against the axis-aligned body (body frame)
            for qx, qy in ((px, py), (px + ex, py + ey)):
                bx = c * qx + s * qy
                by = -s * qx + c * qy
                dx = -rear - bx if -rear - bx > bx - front else bx - front
                dy = abs(by) - half_width
                d = math.hypot(dx if dx > 0.0 else 0.0, dy if dy > 0.0 else 0.0)
                if d < best:
                    best = d
            # the body's corners against the segment
            for wx, wy in corners:
                rx, ry = wx - ax, wy - ay
                t = (rx * ex + ry * ey) / len2
                t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
                gx, gy = rx - t * ex, ry - t * ey
                d = math.sqrt(gx * gx + gy * gy)
                if d < best:
                    best = d
        return best
