"""Run figures with matplotlib's Agg canvas: path on the map (Fig. 5), energies (Fig. 6),
covariances and commands. Inputs are the decoded rows of a run folder (see docs/metrics.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from p2dx_maps.occupancy_file import OccupancyImage

__all__ = [
    "CONTROLLER_ORDER",
    "sonar_hit_points",
    "plot_path",
    "plot_energy",
    "plot_covariances",
    "plot_commands",
]

Row = Mapping[str, Any]
FloatArray = NDArray[np.float64]

# Controller names in R1..R4 order (paper: corridor, point-to-point, avoidance, wall following).
CONTROLLER_ORDER: tuple[str, ...] = ("corridor", "goal", "avoid", "wall")
_COLOURS: dict[str, str] = {
    "corridor": "tab:blue",
    "goal": "tab:green",
    "avoid": "tab:red",
    "wall": "tab:purple",
}
# PNG metadata left out so that the same data gives the same bytes.
_PNG_META: dict[str, str | None] = {"Software": None}
_ROUTE_VIEW_MARGIN_M = 2.0  # around the route and path in a map mission's path plot


def _num(v: Any) -> float:
    """JSON value -> float (``null`` -> nan)."""
    return math.nan if v is None else float(v)


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi, metadata=_PNG_META)
    return path


def _controller_names(cycles: Sequence[Row]) -> list[str]:
    seen: list[str] = []
    for row in (*cycles[:1], *cycles[-1:]):
        for c in row.get("controllers", []):
            if c["name"] not in seen:
                seen.append(c["name"])
    known = [n for n in CONTROLLER_ORDER if n in seen]
    return known + sorted(n for n in seen if n not in CONTROLLER_ORDER)


def _controller_series(
    cycles: Sequence[Row], name: str, key: str, null: float = math.nan
) -> FloatArray:
    """One controller's field per cycle; ``null`` replaces JSON null, nan where absent."""
    out = np.full(len(cycles), math.nan)
    for i, row in enumerate(cycles):
        for c in row.get("controllers", []):
            if c["name"] == name:
                v = c.get(key)
                out[i] = null if v is None else float(v)
                break
    return out


def _times(cycles: Sequence[Row]) -> FloatArray:
    return np.array([_num(r["t"]) for r in cycles], dtype=float)


def _phase_lines(ax: Axes, cycles: Sequence[Row]) -> None:
    first = True
    for row in cycles:
        if row.get("phase_changed"):
            ax.axvline(_num(row["t"]), color="0.4", ls="--", lw=0.8,
                       label="phase change" if first else None)
            first = False


def sonar_hit_points(
    states: Sequence[Row],
    sonar_poses: Sequence[Sequence[float]],
    max_range_mm: float = 5000.0,
) -> FloatArray:
    """World points (mm) hit by sonar echoes: shape (M, 2).

    Each reading r of disc i at robot pose (x, y, θ) lands at the disc's position
    (xᵢ, yᵢ) rotated by θ plus r along θ + θᵢ. ``null`` readings and readings at or beyond
    ``max_range_mm`` (no echo) are skipped.
    """
    poses = np.asarray(sonar_poses, dtype=float).reshape(-1, 3)
    if not states or poses.shape[0] == 0:
        return np.empty((0, 2))
    n_s = poses.shape[0]
    ranges = np.full((len(states), n_s), math.nan)
    pose = np.empty((len(states), 3))
    for i, s in enumerate(states):
        pose[i] = (_num(s["x_mm"]), _num(s["y_mm"]), _num(s["th_rad"]))
        sonar = s.get("sonar_mm") or []
        for j, r in enumerate(sonar[:n_s]):
            ranges[i, j] = _num(r)
    th = pose[:, 2:3]
    sth = np.radians(poses[:, 2])[None, :]
    sx, sy = poses[:, 0][None, :], poses[:, 1][None, :]
    px = pose[:, 0:1] + np.cos(th) * sx - np.sin(th) * sy + ranges * np.cos(th + sth)
    py = pose[:, 1:2] + np.sin(th) * sx + np.cos(th) * sy + ranges * np.sin(th + sth)
    ok = np.isfinite(ranges) & (ranges < max_range_mm)
    return np.column_stack((px[ok], py[ok]))


def plot_path(
    path: Path,
    cycles: Sequence[Row],
    states: Sequence[Row],
    segments: FloatArray | None,
    sonar_poses: Sequence[Sequence[float]] | None,
    start_mm: Sequence[float] | None,
    goal_mm: Sequence[float] | None,
    truth: Sequence[Row] = (),
    dpi: int = 100,
    route_mm: Sequence[Sequence[float]] | None = None,
    grid: OccupancyImage | None = None,
) -> Path:
    """Figure 5: the sonar grid at the end (grey unknown, white free, dark occupied), map
    segments, sonar hit points, the planned route and its waypoints (a map mission), the path
    the runtime believed (localized when the states say ``mcl``, with the dead-reckoned path
    beside it), the true path, start and goal (m)."""
    fig = Figure(figsize=(8, 6))
    ax = fig.add_subplot(1, 1, 1)
    if grid is not None:
        _draw_grid(ax, grid)
    if segments is not None and len(segments):
        seg = np.asarray(segments, dtype=float).reshape(-1, 4) / 1000.0
        xs = np.column_stack((seg[:, 0], seg[:, 2], np.full(len(seg), np.nan))).ravel()
        ys = np.column_stack((seg[:, 1], seg[:, 3], np.full(len(seg), np.nan))).ravel()
        ax.plot(xs, ys, color="k", lw=1.0, label="map")
    if sonar_poses is not None:
        hits = sonar_hit_points(states, sonar_poses) / 1000.0
        if len(hits):
            ax.plot(hits[:, 0], hits[:, 1], ".", color="tab:orange", ms=1.5, label="sonar")
    if route_mm is not None and len(route_mm) > 1:
        route = np.asarray(route_mm, dtype=float).reshape(-1, 2) / 1000.0
        ax.plot(route[:, 0], route[:, 1], color="tab:purple", lw=1.0, ls="--",
                label="planned route")
        ax.plot(route[1:-1, 0], route[1:-1, 1], "D", color="tab:purple", ms=4,
                label="waypoints")
    localized = any(r.get("pose_source") == "mcl" for r in states)
    if localized:
        ox = np.array([_num(r.get("odom_x_mm")) for r in states]) / 1000.0
        oy = np.array([_num(r.get("odom_y_mm")) for r in states]) / 1000.0
        ax.plot(ox, oy, color="tab:gray", lw=1.0, ls="--", label="path (odometry)")
    if cycles:
        x = np.array([_num(r["x_mm"]) for r in cycles]) / 1000.0
        y = np.array([_num(r["y_mm"]) for r in cycles]) / 1000.0
        ax.plot(x, y, color="tab:blue", lw=1.5,
                label="path (localized)" if localized else "path (odometry)")
    if truth:
        tx = np.array([_num(r["x_mm"]) for r in truth]) / 1000.0
        ty = np.array([_num(r["y_mm"]) for r in truth]) / 1000.0
        ax.plot(tx, ty, color="tab:green", lw=1.0, ls=":", label="path (true)")
    if start_mm is not None:
        ax.plot(start_mm[0] / 1000.0, start_mm[1] / 1000.0, "o", color="k", label="start")
    if goal_mm is not None:
        ax.plot(goal_mm[0] / 1000.0, goal_mm[1] / 1000.0, "*", color="tab:red", ms=12,
                label="goal")
    if route_mm is not None and len(route_mm) > 1:
        # a building map is much larger than one mission: show the route and the path only
        pts = [np.asarray(route_mm, dtype=float).reshape(-1, 2) / 1000.0]
        if cycles:
            pts.append(np.column_stack((x, y)))
        box = np.concatenate(pts)
        lo, hi = box.min(axis=0) - _ROUTE_VIEW_MARGIN_M, box.max(axis=0) + _ROUTE_VIEW_MARGIN_M
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Path followed (Fig. 5)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path, dpi)


def _draw_grid(ax: Axes, grid: OccupancyImage) -> None:
    """The occupancy grid beneath everything else, in the map frame (m)."""
    shade = np.full(grid.cells.shape, 0.82)  # unknown
    shade[grid.cells == 0] = 1.0
    shade[grid.cells == 100] = 0.3
    h, w = grid.cells.shape
    x0, y0 = grid.origin_mm[0] / 1000.0, grid.origin_mm[1] / 1000.0
    res = grid.resolution_mm / 1000.0
    ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", interpolation="nearest",
              extent=(x0, x0 + w * res, y0, y0 + h * res), zorder=0)
    ax.plot([], [], "s", color="0.3", ms=5, label="sonar grid (occupied)")


def plot_energy(path: Path, cycles: Sequence[Row], dpi: int = 100) -> Path:
    """Figure 6: total energy and each controller's energy V over time, phase changes dashed."""
    fig = Figure(figsize=(8, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    t = _times(cycles)
    ax.plot(t, [_num(r["total_energy"]) for r in cycles], color="k", lw=1.8, label="total")
    for name in _controller_names(cycles):
        ax.plot(t, _controller_series(cycles, name, "energy"), lw=0.9,
                color=_COLOURS.get(name), label=name)
    _phase_lines(ax, cycles)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("energy V (normalized)")
    ax.set_title("Energy function over time (Fig. 6)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path, dpi)


def plot_covariances(path: Path, cycles: Sequence[Row], dpi: int = 100) -> Path:
    """R1..R4 used by the DIF (v channel) over time, log scale; eliminated (R = ∞) marked x."""
    fig = Figure(figsize=(8, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    t = _times(cycles)
    names = _controller_names(cycles)
    # R = inf (eliminated or out of context) is written as JSON null.
    series = {n: _controller_series(cycles, n, "covariance_v", math.inf) for n in names}
    finite = np.concatenate([s[np.isfinite(s) & (s > 0)] for s in series.values()] or [np.empty(0)])
    top = float(finite.max()) * 3.0 if finite.size else 1.0
    for k, name in enumerate(names):
        s = series[name]
        label = f"R{CONTROLLER_ORDER.index(name) + 1} {name}" if name in CONTROLLER_ORDER else name
        ax.plot(t, np.where(np.isfinite(s), s, np.nan), lw=1.0, color=_COLOURS.get(name),
                label=label)
        elim = np.array([name in r.get("eliminated", []) for r in cycles], dtype=bool)
        elim |= np.isinf(s)
        if elim.any():
            ax.plot(t[elim], np.full(int(elim.sum()), top * (1.0 + 0.3 * k)), "x", ms=3,
                    color=_COLOURS.get(name), label=f"{name} eliminated")
    _phase_lines(ax, cycles)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("covariance R")
    ax.set_title("Controller covariances")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(loc="best", fontsize=7)
    return _save(fig, path, dpi)


def plot_commands(path: Path, cycles: Sequence[Row], dpi: int = 100) -> Path:
    """Fused and per-controller linear (mm/s) and angular (deg/s) velocity over time."""
    fig = Figure(figsize=(8, 6))
    ax_v = fig.add_subplot(2, 1, 1)
    ax_w = fig.add_subplot(2, 1, 2, sharex=ax_v)
    t = _times(cycles)
    for name in _controller_names(cycles):
        colour = _COLOURS.get(name)
        ax_v.plot(t, _controller_series(cycles, name, "v_mm_s"), lw=0.7, color=colour,
                  label=name)
        ax_w.plot(t, _controller_series(cycles, name, "w_deg_s"), lw=0.7, color=colour)
    ax_v.plot(t, [_num(r["fused_v_mm_s"]) for r in cycles], color="k", lw=1.6, label="fused")
    ax_w.plot(t, [_num(r["fused_w_deg_s"]) for r in cycles], color="k", lw=1.6)
    ax_v.set_ylabel("v (mm/s)")
    ax_w.set_ylabel("ω (deg/s)")
    ax_w.set_xlabel("t (s)")
    ax_v.set_title("Commands: fused and per controller")
    for ax in (ax_v, ax_w):
        ax.grid(True, lw=0.3)
    ax_v.legend(loc="best", fontsize=8)
    return _save(fig, path, dpi)
