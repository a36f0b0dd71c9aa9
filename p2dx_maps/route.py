"""Routes on a clearance grid. ``ideal_route``: the shortest among the safest routes (maximin
clearance, then a shortest path inside the safest band, string-pulled), for the Ideal column;
``RoutePlanner``: a map's grid built once, then the shortest route keeping a given clearance
between any two points, simplified into waypoints (for missions). Plus the paper's ideal time
and smoothness figures for a route. Units: mm, mm/s, s, degrees."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from p2dx_maps.route_fit import BodyRect, fit_body
from p2dx_maps.world import FloatArray, World, segment_samples

__all__ = ["Route", "NoRouteError", "RoutePlanner", "ideal_route", "route_time_s",
           "route_smoothness_deg", "resample_route"]

_METRICS = ("chessboard", "euclidean")
_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))
_NEAR_WALL_PENALTY = 2.0  # extra cost per mm driven where the clearance is at its minimum


class NoRouteError(ValueError):
    """No collision-free route exists between the given points for the given robot."""


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """points (P, 2) mm from start to goal; length_mm; min_clearance_mm = least distance from
    the robot's body (a disc of robot_radius_mm) to any solid along the route."""

    points: FloatArray
    length_mm: float
    min_clearance_mm: float


@dataclass(frozen=True, slots=True, eq=False)
class _Grid:
    x0: float
    y0: float
    res: float
    free: NDArray[np.bool_]

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int(round((y - self.y0) / self.res)), int(round((x - self.x0) / self.res))

    def centres(self, rows: NDArray[np.intp], cols: NDArray[np.intp]) -> FloatArray:
        return np.stack([self.x0 + cols * self.res, self.y0 + rows * self.res], axis=1)


def _rasterise(world: World, res: float, margin: float) -> _Grid:
    """Occupancy grid with cell centres on multiples of res (so axis-aligned walls at whole
    multiples of res fall on cell centres)."""
    xmin, ymin, xmax, ymax = world.bounds
    x0 = math.floor((xmin - margin) / res) * res
    y0 = math.floor((ymin - margin) / res) * res
    ncols = int(math.ceil((xmax + margin - x0) / res)) + 1
    nrows = int(math.ceil((ymax + margin - y0) / res)) + 1
    free = np.ones((nrows, ncols), dtype=bool)
    if len(world.segments):
        xs, ys = segment_samples(world.segments, res / 3.0)
        free[np.rint((ys - y0) / res).astype(int), np.rint((xs - x0) / res).astype(int)] = False
    return _Grid(x0, y0, res, free)


def _clearance_grid(grid: _Grid, metric: str) -> FloatArray:
    if metric == "euclidean":
        return np.asarray(ndimage.distance_transform_edt(grid.free), dtype=np.float64) * grid.res
    cells = ndimage.distance_transform_cdt(grid.free, metric="chessboard")
    return np.asarray(cells, dtype=np.float64) * grid.res


def _connected(mask: NDArray[np.bool_], a: tuple[int, int], b: tuple[int, int]) -> bool:
    if not (mask[a] and mask[b]):
        return False
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    return bool(labels[a] == labels[b])


def _bottleneck(clear: FloatArray, a: tuple[int, int], b: tuple[int, int]) -> float:
    """Largest clearance value c with a and b connected inside {clear >= c} (maximin)."""
    top = min(clear[a], clear[b])
    values = np.unique(clear[(clear <= top) & (clear > 0)])
    lo, hi = 0, len(values) - 1
    if hi < 0 or not _connected(clear >= values[0], a, b):
        return 0.0
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if _connected(clear >= values[mid], a, b):
            lo = mid
        else:
            hi = mid - 1
    return float(values[lo])


class _CellGraph:
    """The 8-connected graph of a grid mask's cells, edges weighted by length (mm) times the
    mean of the two cells' costs (1 = no penalty); built once, searched many times."""

    def __init__(self, mask: NDArray[np.bool_], res: float,
                 cost: FloatArray | None = None) -> None:
        rows, cols = np.nonzero(mask)
        index = -np.ones(mask.shape, dtype=np.int64)
        index[rows, cols] = np.arange(rows.size)
        src, dst, wts = [], [], []
        nr, nc = mask.shape
        for dr, dc in _NEIGHBOURS:
            r2, c2 = rows + dr, cols + dc
            ok = (r2 >= 0) & (r2 < nr) & (c2 >= 0) & (c2 < nc)
            ok[ok] = mask[r2[ok], c2[ok]]
            step = res * math.hypot(dr, dc)
            if cost is None:
                w = np.full(int(ok.sum()), step)
            else:
                w = step * 0.5 * (cost[rows[ok], cols[ok]] + cost[r2[ok], c2[ok]])
            src.append(index[rows[ok], cols[ok]])
            dst.append(index[r2[ok], c2[ok]])
            wts.append(w)
        n = rows.size
        self.rows, self.cols, self.index = rows, cols, index
        self.graph = coo_matrix((np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))),
                                shape=(n, n)).tocsr()

    def path(self, a: tuple[int, int], b: tuple[int, int]) -> NDArray[np.intp] | None:
        """Cheapest cell path (P, 2) [row, col] from cell a to cell b; None if unconnected."""
        start, goal = int(self.index[a]), int(self.index[b])
        if start < 0 or goal < 0:
            return None
        dist, pred = dijkstra(self.graph, directed=False, indices=start,
                              return_predecessors=True)
        if not math.isfinite(float(dist[goal])):
            return None
        chain = [goal]
        while chain[-1] != start:
            chain.append(int(pred[chain[-1]]))
        chain.reverse()
        return np.stack([self.rows[chain], self.cols[chain]], axis=1)


def _grid_path(region: NDArray[np.bool_], a: tuple[int, int], b: tuple[int, int],
               res: float) -> NDArray[np.intp]:
    """Shortest 8-connected cell path (P, 2) [row, col] inside region from a to b (connected)."""
    labels, _ = ndimage.label(region, structure=np.ones((3, 3)))
    path = _CellGraph(labels == labels[a], res).path(a, b)
    assert path is not None  # the caller checked a and b are connected
    return path


_SIGHT_BATCH = 32  # sight lines tested per numpy pass in _string_pull
_UNIT_STEPS: dict[int, FloatArray] = {}  # np.linspace(0, 1, n) by n, shared by every sight line


def _unit_steps(n: int) -> FloatArray:
    t = _UNIT_STEPS.get(n)
    if t is None:
        t = _UNIT_STEPS[n] = np.linspace(0.0, 1.0, n)
    return t


def _sight_samples(grid: _Grid, p: FloatArray, qs: FloatArray) -> tuple[NDArray[np.intp], ...]:
    """Grid cells (rows, cols) sampled every quarter cell along the lines from p to each of
    qs (K, 2) mm, one run of samples per line, and where each run starts."""
    d = qs - p
    lengths = np.hypot(d[:, 0], d[:, 1])
    counts = [max(2, int(math.ceil(float(v) / (grid.res / 4.0))) + 1) for v in lengths]
    t = np.concatenate([_unit_steps(n) for n in counts])
    reps = np.array(counts)
    xs = p[0] + t * np.repeat(d[:, 0], reps)
    ys = p[1] + t * np.repeat(d[:, 1], reps)
    r = np.rint((ys - grid.y0) / grid.res).astype(int)
    c = np.rint((xs - grid.x0) / grid.res).astype(int)
    starts = np.concatenate(([0], np.cumsum(reps)[:-1]))
    return r, c, starts


def _string_pull(points: FloatArray, region: NDArray[np.bool_], grid: _Grid) -> FloatArray:
    """Greedy line-of-sight shortcutting: from each kept point jump to the farthest path
    point before the first one not visible from it inside the region. The sight lines from a
    point are tested a batch at a time (the same samples as one at a time)."""
    out = [points[0]]
    i, last = 0, len(points) - 1
    while i < last:
        j = i + 1  # the farthest point reached so far: visible, and all before it
        while j < last:
            ks = np.arange(j + 1, min(last, j + _SIGHT_BATCH) + 1)
            r, c, starts = _sight_samples(grid, points[i], points[ks])
            seen = np.logical_and.reduceat(region[r, c], starts)
            blocked = np.flatnonzero(~seen)
            if blocked.size:
                j = int(ks[blocked[0]]) - 1
                break
            j = int(ks[-1])
        out.append(points[j])
        i = j
    return np.array(out)


def _polyline_length(points: FloatArray) -> float:
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T))) if len(points) > 1 else 0.0


def resample_route(points: FloatArray, step_mm: float) -> FloatArray:
    """Points every step_mm of arc length along the polyline (first and last kept)."""
    pts = np.asarray(points, dtype=np.float64)
    seglen = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    total = float(cum[-1])
    s = np.arange(0.0, total, step_mm)
    if total - s[-1] > 1e-9 * max(1.0, total):
        s = np.append(s, total)
    return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)


def ideal_route(world: World, start_xy: tuple[float, float], goal_xy: tuple[float, float],
                robot_radius_mm: float, *, include_obstacles: bool = False,
                resolution_mm: float = 25.0, metric: str = "chessboard") -> Route:
    """The shortest among the safest routes from start_xy to goal_xy (mm).

    On a grid of resolution_mm: clearance to the building structure (obstacles too when
    include_obstacles); c* = the largest clearance keeping start and goal connected; the
    route = the shortest path inside {clearance >= c* - one cell}, string-pulled so its
    length is geometric. metric "chessboard" (default, L-infinity clearance, square corners
    in axis-aligned buildings: the office gives its 17.0 m centre-line route) or
    "euclidean" (distance_transform_edt; rounds corners by c*). Raises NoRouteError when
    c* < robot_radius_mm or a point lies outside the grid, ValueError for a bad metric.
    """
    if metric not in _METRICS:
        raise ValueError(f"metric must be one of {_METRICS}, got {metric!r}")
    solid = world.with_obstacles(include_obstacles)
    grid = _rasterise(solid, resolution_mm, margin=4 * resolution_mm + robot_radius_mm)
    clear = _clearance_grid(grid, metric)
    cells = [grid.cell(*start_xy), grid.cell(*goal_xy)]
    for (r, c), what in zip(cells, ("start", "goal"), strict=True):
        if not (0 <= r < clear.shape[0] and 0 <= c < clear.shape[1]):
            raise NoRouteError(f"{what} point lies outside world {world.name!r}")
        if clear[r, c] < robot_radius_mm:
            raise NoRouteError(f"{what} point is within {robot_radius_mm} mm of a solid "
                               f"in world {world.name!r}")
    a, b = cells
    c_star = _bottleneck(clear, a, b)
    if c_star < robot_radius_mm:
        raise NoRouteError(f"no route in world {world.name!r} from {start_xy} to {goal_xy} "
                           f"for a robot of radius {robot_radius_mm} mm "
                           f"(best bottleneck clearance {c_star:.0f} mm)")
    region = clear >= max(robot_radius_mm, c_star - resolution_mm)
    path_cells = _grid_path(region, a, b, resolution_mm)
    centres = grid.centres(path_cells[:, 0], path_cells[:, 1])
    centres[0] = start_xy
    centres[-1] = goal_xy
    points = _string_pull(centres, region, grid)
    dense = resample_route(points, resolution_mm / 2.0)
    body_gap = float(np.min(solid.clearance(dense))) - robot_radius_mm
    return Route(points=points, length_mm=_polyline_length(points), min_clearance_mm=body_gap)


class RoutePlanner:
    """A map's clearance grid and cell graph, built once; :meth:`plan` answers routes on it.

    A route keeps ``robot_radius_mm + margin_mm`` (the required clearance) from every line,
    point and (``include_obstacles``) box of the map, to within a grid cell. Where the
    clearance is below required + ``comfort_mm`` each mm costs up to 1 + 2 mm, so routes
    keep to the middle of doorways and narrow corridors when that costs little; comfort_mm = 0
    gives the plain shortest route. ``extra_solids`` (N, 4) mm are planned around too (e.g. a
    map's forbidden lines) without being part of the world. With a ``body`` and
    ``body_fit_mm`` > 0, each route's waypoints are then moved up to that far where the
    body's rectangle would come near (route_fit.py). Raises ValueError for bad sizes.
    """

    def __init__(self, world: World, robot_radius_mm: float, margin_mm: float = 150.0, *,
                 comfort_mm: float = 300.0, resolution_mm: float = 50.0,
                 include_obstacles: bool = True, extra_solids: FloatArray | None = None,
                 body: BodyRect | None = None, body_fit_mm: float = 0.0) -> None:
        if (robot_radius_mm <= 0 or margin_mm < 0 or comfort_mm < 0 or resolution_mm <= 0
                or body_fit_mm < 0):
            raise ValueError("robot_radius_mm and resolution_mm must be > 0, margin_mm, "
                             "comfort_mm and body_fit_mm >= 0")
        solid = world.with_obstacles(include_obstacles)
        if extra_solids is not None and len(extra_solids):
            solid = World(world.name, np.concatenate([solid.walls, extra_solids]),
                          solid.obstacles, world.start, world.goal)
        self.world = world
        self._solid = solid
        self.body = body
        self.body_fit_mm = body_fit_mm if body is not None else 0.0
        self.robot_radius_mm = robot_radius_mm
        self.clearance_mm = robot_radius_mm + margin_mm
        self.comfort_mm = comfort_mm
        self.resolution_mm = resolution_mm
        self._grid = _rasterise(solid, resolution_mm, margin=2 * resolution_mm + self.clearance_mm)
        self._clear = _clearance_grid(self._grid, "euclidean")
        self._free = self._clear >= self.clearance_mm
        shortfall = np.clip((self.clearance_mm + comfort_mm - self._clear) / max(comfort_mm, 1.0),
                            0.0, 1.0)
        self._graph = _CellGraph(self._free, resolution_mm, 1.0 + _NEAR_WALL_PENALTY * shortfall)

    @property
    def cells(self) -> int:
        """Number of cells of the planning grid."""
        return int(self._free.size)

    def clearance_at(self, points: FloatArray) -> FloatArray:
        """Grid clearance (K,) mm at points (K, 2) mm: distance from the nearest cell centre to
        the nearest solid cell (0 outside the grid)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        g = self._grid
        r = np.rint((p[:, 1] - g.y0) / g.res).astype(int)
        c = np.rint((p[:, 0] - g.x0) / g.res).astype(int)
        inside = (r >= 0) & (r < self._clear.shape[0]) & (c >= 0) & (c < self._clear.shape[1])
        out = np.zeros(len(p))
        out[inside] = self._clear[r[inside], c[inside]]
        return out

    def _snap(self, xy: tuple[float, float], what: str) -> tuple[int, int]:
        """The free cell of xy, or the nearest free cell within 2 x the required clearance (a
        dock or a goal close to a wall); NoRouteError naming ``what`` if there is none."""
        g = self._grid
        r, c = g.cell(*xy)
        nr, nc = self._free.shape
        if not (0 <= r < nr and 0 <= c < nc):
            raise NoRouteError(f"{what} ({xy[0] / 1000:.2f}, {xy[1] / 1000:.2f}) m lies outside "
                               f"map {self.world.name!r}")
        if self._free[r, c]:
            return r, c
        k = int(math.ceil(2 * self.clearance_mm / g.res))
        r0, c0 = max(0, r - k), max(0, c - k)
        rows, cols = np.nonzero(self._free[r0:r + k + 1, c0:c + k + 1])
        if rows.size == 0:
            raise NoRouteError(f"{what} ({xy[0] / 1000:.2f}, {xy[1] / 1000:.2f}) m has no free "
                               f"space within {2 * self.clearance_mm:.0f} mm in map "
                               f"{self.world.name!r} (clearance {self.clearance_mm:.0f} mm)")
        best = int(np.argmin((rows + r0 - r) ** 2 + (cols + c0 - c) ** 2))
        return int(rows[best] + r0), int(cols[best] + c0)

    def _line_clear(self, p: FloatArray, q: FloatArray, threshold: float) -> bool:
        n = max(2, int(math.ceil(float(np.hypot(*(q - p))) / (self.resolution_mm / 2.0))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        return bool(np.all(self.clearance_at(p + t * (q - p)) >= threshold))

    def _pull(self, pts: FloatArray, cells: NDArray[np.intp]) -> FloatArray:
        """Greedy string pulling that never trades clearance: at every point a shortcut must
        keep the clearance the cell path it replaces has at the same fraction of its length
        (capped at required + comfort, less one cell, never below required). A shortcut
        past a door post toward a narrow gap is refused even where the gap itself is
        narrower, so the route enters a gap along its axis; corners and doorways stay as
        vertices."""
        along = self._clear[cells[:, 0], cells[:, 1]]
        cap = self.clearance_mm + self.comfort_mm
        keep = [0]
        i, last = 0, len(pts) - 1
        while i < last:
            j = i + 1
            while j < last and self._shortcut_keeps(pts, along, i, j + 1, cap):
                j += 1
            keep.append(j)
            i = j
        return pts[keep]

    def _shortcut_keeps(self, pts: FloatArray, along: FloatArray, i: int, k: int,
                        cap: float) -> bool:
        """Whether the straight line from cell-path point ``i`` to ``k`` keeps, at each of
        its samples, the clearance of the cell path at the same fraction (see _pull)."""
        p, q = pts[i], pts[k]
        n = max(2, int(math.ceil(float(np.hypot(*(q - p))) / (self.resolution_mm / 2.0))) + 1)
        t = np.linspace(0.0, 1.0, n)
        idx = np.rint(i + t * (k - i)).astype(np.intp)
        need = np.maximum(self.clearance_mm, np.minimum(along[idx], cap) - self.resolution_mm)
        return bool(np.all(self.clearance_at(p + t[:, None] * (q - p)) >= need))

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             goal_name: str = "goal") -> Route:
        """The route from start_xy to goal_xy (mm): points = start, the waypoints at corners and
        doorways, goal. Raises NoRouteError naming ``goal_name`` when there is none."""
        a = self._snap(start_xy, "start")
        b = self._snap(goal_xy, goal_name)
        cells = self._graph.path(a, b)
        if cells is None:
            raise NoRouteError(f"no route to {goal_name} ({goal_xy[0] / 1000:.2f}, "
                               f"{goal_xy[1] / 1000:.2f}) m in map {self.world.name!r} keeping "
                               f"{self.clearance_mm:.0f} mm from walls")
        centres = self._grid.centres(cells[:, 0], cells[:, 1])
        pulled = self._pull(centres, cells)
        pts = [np.asarray(start_xy, dtype=np.float64), *pulled[1:-1],
               np.asarray(goal_xy, dtype=np.float64)]
        if len(pulled) > 1 and float(np.hypot(*(pulled[0] - pts[0]))) > self.resolution_mm:
            pts.insert(1, pulled[0])  # the start was snapped: first leave the wall
        if len(pulled) > 1 and float(np.hypot(*(pulled[-1] - pts[-1]))) > self.resolution_mm:
            pts.insert(len(pts) - 1, pulled[-1])
        points = np.array(pts)
        if self.body is not None and self.body_fit_mm > 0.0:
            points = fit_body(points, self._solid, self.body, reach_mm=self.body_fit_mm)
        dense = resample_route(points, self.resolution_mm / 2.0)
        gap = float(np.min(self.clearance_at(dense))) - self.robot_radius_mm
        return Route(points=points, length_mm=_polyline_length(points), min_clearance_mm=gap)


def route_time_s(length_mm: float, v_max_mm_s: float) -> float:
    """Time (s) to drive length_mm at a constant v_max_mm_s."""
    if v_max_mm_s <= 0:
        raise ValueError(f"v_max_mm_s must be > 0, got {v_max_mm_s}")
    return length_mm / v_max_mm_s


def route_smoothness_deg(points: FloatArray, v_max_mm_s: float, dt_s: float) -> float:
    """Mean |delta heading| (deg) between consecutive samples of the route driven at
    v_max_mm_s and sampled every dt_s (the paper's smoothness index, ideal value)."""
    step = v_max_mm_s * dt_s
    if step <= 0:
        raise ValueError("v_max_mm_s and dt_s must be > 0")
    samples = resample_route(points, step)
    d = np.diff(samples, axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-9]
    if len(d) < 2:
        return 0.0
    heading = np.arctan2(d[:, 1], d[:, 0])
    dth = np.angle(np.exp(1j * np.diff(heading)))
    return float(np.degrees(np.mean(np.abs(dth))))
