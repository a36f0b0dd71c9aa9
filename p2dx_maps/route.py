"""The ideal route of a world: the shortest among the safest routes (maximin clearance on a
grid, then a shortest path inside the safest band, string-pulled), plus the paper's ideal
time and smoothness figures for a route. Units: mm, mm/s, s, degrees."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from p2dx_maps.world import FloatArray, World

__all__ = ["Route", "NoRouteError", "ideal_route", "route_time_s", "route_smoothness_deg",
           "resample_route"]

_METRICS = ("chessboard", "euclidean")
_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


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
    seg = world.segments
    if len(seg):
        lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        counts = np.maximum(2, np.ceil(lengths / (res / 3.0)).astype(int) + 1)
        idx = np.repeat(np.arange(len(seg)), counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        t = (np.arange(idx.size) - np.repeat(starts, counts)) / np.repeat(counts - 1, counts)
        xs = seg[idx, 0] + t * (seg[idx, 2] - seg[idx, 0])
        ys = seg[idx, 1] + t * (seg[idx, 3] - seg[idx, 1])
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


def _grid_path(region: NDArray[np.bool_], a: tuple[int, int], b: tuple[int, int],
               res: float) -> NDArray[np.intp]:
    """Shortest 8-connected cell path (P, 2) [row, col] inside region from a to b."""
    labels, _ = ndimage.label(region, structure=np.ones((3, 3)))
    comp = labels == labels[a]
    rows, cols = np.nonzero(comp)
    index = -np.ones(region.shape, dtype=np.int64)
    index[rows, cols] = np.arange(rows.size)
    src, dst, wts = [], [], []
    nr, nc = region.shape
    for dr, dc in _NEIGHBOURS:
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < nr) & (c2 >= 0) & (c2 < nc)
        ok[ok] = comp[r2[ok], c2[ok]]
        src.append(index[rows[ok], cols[ok]])
        dst.append(index[r2[ok], c2[ok]])
        wts.append(np.full(int(ok.sum()), res * math.hypot(dr, dc)))
    n = rows.size
    graph = coo_matrix((np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))),
                       shape=(n, n)).tocsr()
    start, goal = int(index[a]), int(index[b])
    _, pred = dijkstra(graph, directed=False, indices=start, return_predecessors=True)
    chain = [goal]
    while chain[-1] != start:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    return np.stack([rows[chain], cols[chain]], axis=1)


def _visible(region: NDArray[np.bool_], grid: _Grid, p: FloatArray, q: FloatArray) -> bool:
    n = max(2, int(math.ceil(float(np.hypot(*(q - p))) / (grid.res / 4.0))) + 1)
    t = np.linspace(0.0, 1.0, n)
    xs = p[0] + t * (q[0] - p[0])
    ys = p[1] + t * (q[1] - p[1])
    r = np.rint((ys - grid.y0) / grid.res).astype(int)
    c = np.rint((xs - grid.x0) / grid.res).astype(int)
    return bool(np.all(region[r, c]))


def _string_pull(points: FloatArray, region: NDArray[np.bool_], grid: _Grid) -> FloatArray:
    """Greedy line-of-sight shortcutting: from each kept point jump to the farthest path
    point still visible inside the region."""
    out = [points[0]]
    i, last = 0, len(points) - 1
    while i < last:
        j = i + 1
        while j < last and _visible(region, grid, points[i], points[j + 1]):
            j += 1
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
