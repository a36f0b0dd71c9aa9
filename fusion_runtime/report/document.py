"""Table 3 formatting and the run report (report.md + PNGs) of a run folder.

Folder layout and field meanings: docs/metrics.md. ``report.md`` depends only on the files of
the folder, so :func:`rebuild_report` reproduces it byte for byte.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion_runtime.report import plots
from fusion_runtime.report.jsonl import Row, read_jsonl
from fusion_runtime.report.metrics import PAPER_TABLE3
from fusion_runtime.report.run_folder import moving_span, truth_metrics
from p2dx_maps.map_format import load_map
from p2dx_maps.occupancy_file import OccupancyImage, read_occupancy

__all__ = [
    "RunData",
    "load_run",
    "load_map_segments",
    "format_table3",
    "table3_markdown",
    "render_report",
    "write_report",
    "rebuild_report",
]

# (key, label, unit, format) of each Table 3 row, in the paper's order.
_ROWS: tuple[tuple[str, str, str, str], ...] = (
    ("safety_mm", "Safety", "mm", "{:.0f}"),
    ("average_velocity_mm_s", "Average velocity", "mm/s", "{:.0f}"),
    ("smoothness_deg", "Smoothness", "°", "{:.2f}"),
    ("smoothness_cycle_deg", "Smoothness (per cycle)", "°", "{:.2f}"),
    ("travelled_distance_m", "Travelled distance", "m", "{:.2f}"),
    ("elapsed_time_s", "Elapsed time", "s", "{:.2f}"),
)
_MISSING = "—"
_FIGURES: tuple[tuple[str, str], ...] = (
    ("path.png", "Path followed, map and sonar echoes (Fig. 5)"),
    ("energy.png", "Energy over time, phase changes dashed (Fig. 6)"),
    ("covariances.png", "Covariances R1..R4 (log), eliminations marked"),
    ("commands.png", "Fused and per-controller commands"),
)


def _read_json(path: Path) -> Row:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON: {exc.msg}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return data


@dataclass(frozen=True, slots=True)
class RunData:
    """Decoded contents of a run folder (JSON rows; ``null`` kept as ``None``)."""

    run_dir: Path
    run: Row
    metrics: Row
    cycles: list[Row]
    states: list[Row]
    truth: list[Row]
    grid: OccupancyImage | None = None  # the sonar grid at the end (grid.yaml, grid.pgm)


def load_run(run_dir: Path) -> RunData:
    """Read run.json, metrics.json, cycles.jsonl, states.jsonl, and truth.jsonl and the sonar
    grid (grid.yaml with grid.pgm) where they are.

    Raises:
        FileNotFoundError: if ``run_dir`` or its cycles.jsonl does not exist.
        ValueError: on malformed JSON (message names the file).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "cycles.jsonl").exists():
        raise FileNotFoundError(f"{run_dir / 'cycles.jsonl'}: no such file (not a run folder?)")
    run = _read_json(run_dir / "run.json")
    metrics = _read_json(run_dir / "metrics.json")
    truth = read_jsonl(run_dir / "truth.jsonl")
    if truth and "truth" not in metrics and "collisions" not in metrics:
        # a `p2dx run` folder given the emulator's truth file afterwards
        metrics = _with_truth(metrics, truth, run.get("goal"))
    return RunData(
        run_dir=run_dir,
        run=run,
        metrics=metrics,
        cycles=read_jsonl(run_dir / "cycles.jsonl"),
        states=read_jsonl(run_dir / "states.jsonl"),
        truth=truth,
        grid=read_occupancy(run_dir / "grid.yaml") if (run_dir / "grid.yaml").exists() else None,
    )


def _with_truth(metrics: Row, truth: list[Row], goal: Any) -> Row:
    """Metrics plus the Truth column, collisions and the true final error, for a folder that
    got its truth.jsonl from ``p2dx sim --truth`` (only the moving span counts)."""
    period = float(metrics.get("smoothness_period_s") or 0.2)
    tm, collisions = truth_metrics(moving_span(truth), period)
    out = {**metrics, "truth": tm, "collisions": collisions}
    if goal is not None:
        last = truth[-1]
        out["final_error_true_m"] = math.hypot(float(goal[0]) - float(last["x_mm"]),
                                               float(goal[1]) - float(last["y_mm"])) / 1000.0
    return out


def load_map_segments(path: Path) -> NDArray[np.float64]:
    """Line segments (mm), shape (N, 4), from the ``LINES`` section of an ARIA .map file.

    Raises:
        ValueError: naming the file and line of a malformed segment.
    """
    segs: list[list[float]] = []
    in_lines = False
    for lineno, raw in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        word = raw.strip()
        if word in ("LINES", "DATA"):
            in_lines = word == "LINES"
            continue
        if in_lines and word:
            parts = word.split()
            try:
                segs.append([float(p) for p in parts[:4]])
            except ValueError as exc:
                raise ValueError(f"{path}:{lineno}: bad segment {word!r}") from exc
            if len(parts) < 4:
                raise ValueError(f"{path}:{lineno}: bad segment {word!r}")
    return np.asarray(segs, dtype=float).reshape(-1, 4)


def _cell(key: str, fmt: str, unit: str, values: Mapping[str, Any] | None) -> str:
    if values is None:
        return _MISSING
    v = values.get(key)
    if v is None:
        return "no echo" if key == "safety_mm" and key in values else _MISSING
    f = float(v)
    if math.isinf(f):
        return "no echo" if key == "safety_mm" else _MISSING
    sep = "" if unit == "°" else " "
    return fmt.format(f) + sep + unit


def _table_rows(metrics: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    ideal = metrics.get("ideal") or {}
    truth = metrics.get("truth")
    header = ["Index", "This run"] + (["Truth"] if truth else []) + ["Paper", "Ideal"]
    rows = []
    for key, label, unit, fmt in _ROWS:
        row = [label, _cell(key, fmt, unit, metrics)]
        if truth:
            row.append(_cell(key, fmt, unit, truth))
        row += [_cell(key, fmt, unit, PAPER_TABLE3), _cell(key, fmt, unit, ideal)]
        rows.append(row)
    return header, rows


def format_table3(metrics: Mapping[str, Any]) -> str:
    """Table 3 for a terminal: index | this run [| truth] | paper | ideal, aligned, with units.

    ``metrics`` has the keys of :data:`fusion_runtime.report.metrics.INDEX_KEYS`, optionally
    ``ideal`` (from the world and route; "—" where missing) and ``truth`` dicts of the same keys.
    """
    header, rows = _table_rows(metrics)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=False)]
        return "  ".join([first, *rest]).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(r) for r in rows)]) + "\n"


def table3_markdown(metrics: Mapping[str, Any]) -> str:
    """Table 3 as a Markdown table (same columns as :func:`format_table3`)."""
    header, rows = _table_rows(metrics)
    align = "|".join(["---"] + ["---:"] * (len(header) - 1))
    out = ["| " + " | ".join(header) + " |", "|" + align + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def _fmt_xy(v: Any) -> str:
    if not isinstance(v, (list, tuple)) or len(v) < 2 or v[0] is None or v[1] is None:
        return _MISSING
    text = f"({float(v[0]) / 1000.0:.2f} m, {float(v[1]) / 1000.0:.2f} m)"
    if len(v) > 2 and v[2] is not None:
        text += f", θ {float(v[2]):.1f}°"
    return text


def _timing_lines(cycles: Sequence[Row]) -> list[str]:
    if not cycles:
        return ["- no cycles recorded"]
    t = np.array([float(r["t"]) for r in cycles])
    compute = np.array([float(r["compute_s"] or 0.0) for r in cycles]) * 1e6
    late = sum(1 for r in cycles if r.get("late"))
    period = float(np.mean(np.diff(t))) * 1000.0 if len(t) > 1 else 0.0
    return [
        f"- cycles: {len(cycles)} over {t[-1] - t[0]:.2f} s, mean period {period:.1f} ms",
        f"- compute time: p50 {np.percentile(compute, 50):.0f} µs, "
        f"p99 {np.percentile(compute, 99):.0f} µs, max {compute.max():.0f} µs",
        f"- late cycles (missed deadline): {late}",
    ]


def _phase_lines(cycles: Sequence[Row]) -> list[str]:
    changes = [float(r["t"]) for r in cycles if r.get("phase_changed")]
    lines = [f"- phase changes: {len(changes)}"]
    if changes:
        lines.append("- at t = " + ", ".join(f"{t:.1f}" for t in changes) + " s")
    counts: dict[str, int] = {}
    for r in cycles:
        for name in r.get("eliminated") or []:
            counts[name] = counts.get(name, 0) + 1
    for name in plots.CONTROLLER_ORDER + tuple(sorted(set(counts) - set(plots.CONTROLLER_ORDER))):
        if name in counts:
            lines.append(f"- {name} eliminated in {counts[name]} cycles")
    return lines


def _route_lines(run: Mapping[str, Any]) -> list[str]:
    """A map mission's route and its expected odometry error; nothing without a route."""
    route = run.get("route")
    if not route:
        return []
    names = route.get("names") or []
    lines = [f"- route: {run.get('start_name', 'start')} -> {run.get('goal_name', 'goal')}, "
             f"{float(route['length_mm']) / 1000:.2f} m, {len(names)} waypoints "
             f"({', '.join(names)}), clearance {float(route['clearance_mm']):.0f} mm"]
    drift = run.get("odometry_drift_expected_mm")
    if drift is not None:
        lines.append(f"- expected odometry error at the goal: {float(drift) / 1000:.2f} m "
                     "(route.odometry_error_ratio x route length)")
    return lines


def render_report(data: RunData) -> str:
    """report.md text from the folder's data alone (deterministic, no clock reads)."""
    run, metrics = data.run, data.metrics
    title = run.get("world") or "run"
    lines = [f"# Run report: {title}", ""]
    for label, key in (("started", "started"), ("seed", "seed"), ("map", "map")):
        if run.get(key) is not None:
            lines.append(f"- {label}: {run[key]}")
    lines.append(f"- start: {_fmt_xy(run.get('start'))}")
    lines.append(f"- goal: {_fmt_xy(run.get('goal'))}")
    reached = metrics.get("goal_reached")
    lines.append(f"- goal reached: {_MISSING if reached is None else ('yes' if reached else 'no')}")
    err = metrics.get("final_error_m")
    lines.append(f"- final error: {_MISSING if err is None else f'{float(err):.3f} m'}")
    true_err = metrics.get("final_error_true_m")
    if true_err is not None:
        lines.append(f"- final error by true pose: {float(true_err):.3f} m")
    coll = metrics.get("collisions")
    lines.append(f"- collisions: {_MISSING if coll is None else int(coll)}")
    lines += _route_lines(run)
    if data.grid is not None:
        g = data.grid
        lines.append(f"- sonar grid at the end: {g.cells.shape[1]} x {g.cells.shape[0]} cells of "
                     f"{g.resolution_mm:g} mm, {int((g.cells == 100).sum())} occupied, "
                     f"{int((g.cells == 0).sum())} free (grid.pgm, grid.yaml: map_server's "
                     "files)")
    lines += ["", "## Table 3: performance indexes", "", table3_markdown(metrics).rstrip("\n"), ""]
    period = float(metrics.get("smoothness_period_s") or 0.2)
    lines.append(f"Smoothness is the mean |Δθ| between headings resampled every {period:g} s; "
                 "the per-cycle figure uses every control cycle.")
    lines += ["", "## Cycle timing", "", *_timing_lines(data.cycles)]
    lines += ["", "## Navigation phases", "", *_phase_lines(data.cycles)]
    lines += ["", "## Figures", ""]
    for name, caption in _FIGURES:
        lines += [f"![{caption}]({name})", "", f"[{name}]({name}): {caption}", ""]
    return "\n".join(lines).rstrip("\n") + "\n"


def _segments_from_run(data: RunData) -> NDArray[np.float64] | None:
    segs = data.run.get("segments")
    if segs:
        return np.asarray(segs, dtype=float).reshape(-1, 4)
    map_path = data.run.get("map")
    if map_path:
        p = Path(map_path)
        p = p if p.is_absolute() or p.exists() else data.run_dir / p
        if p.exists() and data.run.get("route"):
            return load_map(p).segments  # a map mission: its points and boxes too
        if p.exists():
            return load_map_segments(p)
    return None


def write_report(
    run_dir: Path,
    world_segments: NDArray[np.float64] | None,
    sonar_poses: Sequence[Sequence[float]] | None = None,
    dpi: int = 100,
) -> Path:
    """Write report.md and path/energy/covariances/commands.png into ``run_dir``.

    Args:
        run_dir: the run folder (must contain cycles.jsonl).
        world_segments: map segments (mm, shape (N, 4)); ``None`` = from run.json
            (``segments``, else the ARIA ``map`` file).
        sonar_poses: (x_mm, y_mm, th_deg) per disc; ``None`` = run.json ``sonar_poses``.
        dpi: resolution of the PNGs.

    Returns:
        The path of report.md.
    """
    data = load_run(Path(run_dir))
    segs = world_segments if world_segments is not None else _segments_from_run(data)
    poses = sonar_poses if sonar_poses is not None else data.run.get("sonar_poses")
    out = data.run_dir
    plots.plot_path(out / "path.png", data.cycles, data.states, segs, poses,
                    data.run.get("start"), data.run.get("goal"), data.truth, dpi,
                    route_mm=(data.run.get("route") or {}).get("points"), grid=data.grid)
    plots.plot_energy(out / "energy.png", data.cycles, dpi)
    plots.plot_covariances(out / "covariances.png", data.cycles, dpi)
    plots.plot_commands(out / "commands.png", data.cycles, dpi)
    report = out / "report.md"
    report.write_text(render_report(data), encoding="utf-8")
    return report


def rebuild_report(run_dir: Path) -> Path:
    """The same report from the folder's files only (``p2dx report RUN_DIR``)."""
    return write_report(Path(run_dir), None)
