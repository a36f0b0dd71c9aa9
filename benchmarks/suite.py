"""The fusion methods against each other on a scenario suite: the office experiment plus N
seeded random offices, each run through the real emulator (lockstep, own pty) for every method.

``python -m benchmarks.suite [--offices N] [--methods dif,winner,...] [--jobs 2] [--out FILE]
[--markdown FILE]``. Success = goal reached and zero collisions; the Table 3 indexes are
summarized (mean, p5, p95) over the successful runs of each method.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.stats import percentile

__all__ = ["SuiteOptions", "Scenario", "scenarios", "run_suite", "summarize_runs",
           "format_table", "format_markdown", "main"]

METHODS: tuple[str, ...] = ("dif", "weighted", "winner", "mean", "priority")

#: Table 3 index -> (label, unit, format) as the tables print them.
INDEXES: dict[str, tuple[str, str, str]] = {
    "safety_mm": ("safety", "mm", ".0f"),
    "average_velocity_mm_s": ("avg velocity", "mm/s", ".0f"),
    "smoothness_deg": ("smoothness", "deg", ".2f"),
    "travelled_distance_m": ("travelled", "m", ".1f"),
    "elapsed_time_s": ("elapsed", "s", ".1f"),
}


@dataclass(frozen=True, slots=True)
class SuiteOptions:
    """What the suite runs: ``offices`` random offices (seeds 0..offices-1) plus the office
    experiment, for each of ``methods``, on ``jobs`` worker processes."""

    offices: int = 50
    methods: tuple[str, ...] = METHODS
    jobs: int = 2
    include_office: bool = True
    sonar_model: str = "single"  # emulator sonar projection: single | closest
    sonar_noise_mm: float = 0.0  # emulator sonar noise std, mm


@dataclass(frozen=True, slots=True)
class Scenario:
    """One world: a bundled world name (``office``) or a random office seed."""

    name: str
    seed: int
    random_office: bool


def scenarios(opts: SuiteOptions) -> list[Scenario]:
    """The office experiment first, then ``random_office(0..offices-1)``."""
    out = [Scenario("office", 0, False)] if opts.include_office else []
    out.extend(Scenario(f"random_office_{s}", s, True) for s in range(opts.offices))
    return out


#: a mission's robot-time budget: ``max(BUDGET_MIN_S, BUDGET_FACTOR * ideal time)``, the ideal
#: time being the ideal route at v_max. A stuck baseline then costs seconds, not 600 robot-s.
BUDGET_FACTOR = 2.0
BUDGET_MIN_S = 60.0


def _config(method: str, max_duration_s: float) -> Any:
    from fusion_runtime.config import Config

    base = Config()
    return base.model_copy(update={
        "telemetry": base.telemetry.model_copy(update={"enabled": False}),
        "fusion": base.fusion.model_copy(update={"method": method}),
        "loop": base.loop.model_copy(update={"max_duration_s": max_duration_s}),
    })


def _budget_s(world: str) -> float:
    """Robot-time budget (s) for the world's own start and goal."""
    from fusion_runtime.config import Config
    from p2dx_maps.route import ideal_route
    from p2dx_maps.worlds import load_world

    w = load_world(world)
    if w.goal is None:
        raise ValueError(f"world {w.name} has no goal")
    route = ideal_route(w, w.start[:2], w.goal, 250.0)
    return max(BUDGET_MIN_S, BUDGET_FACTOR * route.length_mm / Config().metrics.v_max_mm_s)


def run_one(job: tuple[Scenario, str] | tuple[Scenario, str, str, float]) -> dict[str, Any]:
    """One mission (worker entry point): its metrics, or ``error`` if it could not run.
    job = (scenario, method[, sonar model, sonar noise mm]); default sonar: single, 0 mm."""
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission

    scenario, method = job[0], job[1]
    sonar_model, sonar_noise = (job[2], job[3]) if len(job) == 4 else ("single", 0.0)
    tmp = Path(tempfile.mkdtemp(prefix="p2dx-suite-"))
    row: dict[str, Any] = {"scenario": scenario.name, "seed": scenario.seed, "method": method}
    t0 = time.perf_counter()
    try:
        world = scenario.name
        if scenario.random_office:
            from p2dx_maps.map_format import dump_map
            from p2dx_maps.world_gen import random_office

            map_path = tmp / f"{scenario.name}.map"
            map_path.write_text(dump_map(random_office(scenario.seed)), encoding="utf-8")
            world = str(map_path)
        budget = _budget_s(world)
        row["budget_s"] = budget
        res = run_office_mission(DemoOptions(world=world, goal=None, cfg=_config(method, budget),
                                             out_dir=tmp / "out", quiet=True, seed=scenario.seed,
                                             sonar_model=sonar_model,
                                             sonar_noise_mm=sonar_noise))
        m = res.metrics
        row.update({k: m[k] for k in INDEXES})
        row.update({"goal_reached": bool(m["goal_reached"]), "collisions": int(m["collisions"]),
                    "final_error_m": m["final_error_m"], "outcome": m.get("outcome"),
                    "ideal": m.get("ideal")})
    except Exception as exc:  # one broken mission must not hide the rest of the suite
        row["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _bar(done: int, total: int, width: int = 30) -> None:
    fill = width * done // total if total else width
    print(f"\r[{'#' * fill}{' ' * (width - fill)}] {done}/{total}", end="", file=sys.stderr,
          flush=True)


def run_suite(opts: SuiteOptions, progress: bool = True) -> list[dict[str, Any]]:
    """Run every (scenario, method) pair; rows in scenario-then-method order."""
    jobs = [(s, m, opts.sonar_model, opts.sonar_noise_mm)
            for s in scenarios(opts) for m in opts.methods]
    tick: Callable[[int, int], None] = _bar if progress else (lambda done, total: None)
    rows: list[dict[str, Any]] = []
    tick(0, len(jobs))
    if opts.jobs <= 1:
        for job in jobs:
            rows.append(run_one(job))
            tick(len(rows), len(jobs))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(opts.jobs, maxtasksperchild=20) as pool:
            for row in pool.imap_unordered(run_one, jobs):
                rows.append(row)
                tick(len(rows), len(jobs))
    if progress:
        print(file=sys.stderr)
    order = {(job[0].name, job[1]): i for i, job in enumerate(jobs)}
    rows.sort(key=lambda r: order[(r["scenario"], r["method"])])
    return rows


def _stats(values: Sequence[float]) -> dict[str, float | int]:
    mean = sum(values) / len(values) if values else math.nan
    return {"mean": mean, "p5": percentile(values, 5.0), "p95": percentile(values, 95.0),
            "n": len(values)}


def summarize_runs(rows: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Per method: success rate, collisions, errors, and the indexes over successful runs."""
    out: dict[str, Any] = {}
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        ran = [r for r in mine if "error" not in r]
        ok = [r for r in ran if r["goal_reached"] and r["collisions"] == 0]
        out[method] = {
            "runs": len(mine),
            "errors": len(mine) - len(ran),
            "success": len(ok),
            "success_rate": len(ok) / len(mine) if mine else math.nan,
            "goal_reached": sum(1 for r in ran if r["goal_reached"]),
            "collisions_total": sum(r["collisions"] for r in ran),
            "runs_with_collisions": sum(1 for r in ran if r["collisions"] > 0),
            "failed_scenarios": [r["scenario"] for r in mine if r not in ok],
            "indexes": {k: _stats([float(r[k]) for r in ok]) for k in INDEXES},
        }
    return out


def _cell(s: dict[str, Any], key: str) -> str:
    fmt = INDEXES[key][2]
    st = s["indexes"][key]
    if not st["n"]:
        return "n/a"
    return f"{format(st['mean'], fmt)} [{format(st['p5'], fmt)}..{format(st['p95'], fmt)}]"


def _table_rows(summary: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    head = ["method", "success", "runs w/ collisions (total)", "errors"] + [
        f"{label} ({unit})" for label, unit, _ in INDEXES.values()]
    body = []
    for method, s in summary.items():
        body.append([method, f"{s['success']}/{s['runs']} ({s['success_rate']:.0%})",
                     f"{s['runs_with_collisions']} ({s['collisions_total']})", str(s["errors"])]
                    + [_cell(s, k) for k in INDEXES])
    return head, body


def format_table(summary: dict[str, Any]) -> str:
    """Plain-text table; index cells are ``mean [p5..p95]`` over successful runs."""
    head, body = _table_rows(summary)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) for r in [head, *body])


def format_markdown(summary: dict[str, Any]) -> str:
    """The same table in Markdown."""
    head, body = _table_rows(summary)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.extend("| " + " | ".join(r) + " |" for r in body)
    return "\n".join(lines) + "\n"


def _parse_methods(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in METHODS]
    if bad or not names:
        raise SystemExit(f"--methods: unknown method {', '.join(bad) or repr(text)}; "
                         f"known: {', '.join(METHODS)}")
    return names


def suite_results(opts: SuiteOptions, progress: bool = True) -> dict[str, Any]:
    """Run the suite and return the JSON-ready results (options, summary, every run)."""
    t0 = time.perf_counter()
    rows = run_suite(opts, progress)
    return {
        "options": {"offices": opts.offices, "methods": list(opts.methods), "jobs": opts.jobs,
                    "include_office": opts.include_office, "sonar_model": opts.sonar_model,
                    "sonar_noise_mm": opts.sonar_noise_mm, "budget_factor": BUDGET_FACTOR,
                    "budget_min_s": BUDGET_MIN_S},
        "wall_s": time.perf_counter() - t0,
        "summary": summarize_runs(rows, opts.methods),
        "runs": rows,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; exit 0 once the figures are written (the suite passes or fails nothing)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.suite", description=__doc__)
    ap.add_argument("--offices", type=int, default=50, help="random offices, seeds 0..N-1")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--no-office", action="store_true", help="skip the office experiment")
    ap.add_argument("--sonar-model", choices=("single", "closest"), default="single",
                    help="emulator sonar projection (default single)")
    ap.add_argument("--sonar-noise", type=float, default=0.0, metavar="MM",
                    help="emulator sonar noise std (mm)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/p2dx-suite.json"),
                    help="results JSON (default /tmp/p2dx-suite.json)")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table as Markdown")
    args = ap.parse_args(argv)
    if args.offices < 0 or args.jobs < 1:
        raise SystemExit("--offices must be >= 0 and --jobs >= 1")
    opts = SuiteOptions(offices=args.offices, methods=_parse_methods(args.methods),
                        jobs=args.jobs, include_office=not args.no_office,
                        sonar_model=args.sonar_model, sonar_noise_mm=args.sonar_noise)
    results = suite_results(opts)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(format_table(results["summary"]))
    print(f"{len(results['runs'])} missions in {results['wall_s']:.0f} s; results in {args.out}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(format_markdown(results["summary"]), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
