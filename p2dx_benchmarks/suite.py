"""The fusion methods against each other on a scenario suite: the office experiment plus N
seeded random offices, each run through the real emulator (batch link: lockstep, in memory) for every method.

``python -m p2dx_benchmarks.suite [--offices N] [--methods dif,winner,...] [--jobs N]
[--dask ADDRESS|local] [--out FILE] [--markdown FILE]``. Success = goal reached and zero
collisions; the Table 3 indexes are summarized (mean, p5, p95) over the successful runs of each
method. The missions run serially, on local processes or on a Dask cluster, and give the same
results on each; only the ``wall_clock`` part of the JSON differs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p2dx_benchmarks.executors import ExecutorError, add_executor_arguments, open_executor
from p2dx_benchmarks.progress_bar import ProgressBar
from p2dx_benchmarks.stats import percentile
from p2dx_benchmarks.suite_mission import (
    BUDGET_FACTOR,
    BUDGET_MIN_S,
    INDEXES,
    MissionSpec,
    Scenario,
    run_one,
)

__all__ = ["METHODS", "SuiteOptions", "Scenario", "MissionSpec", "SuiteRun", "scenarios",
           "mission_specs", "run_suite", "summarize_runs", "parse_methods", "wall_clock",
           "suite_results", "WALL_CLOCK_KEY", "format_table", "format_markdown", "main"]

METHODS: tuple[str, ...] = ("dif", "weighted", "winner", "mean", "priority")

#: the one sub-object of the results that depends on the machine, not on the seeds.
WALL_CLOCK_KEY = "wall_clock"


@dataclass(frozen=True, slots=True)
class SuiteOptions:
    """What the suite runs: ``offices`` random offices (seeds 0..offices-1) plus the office
    experiment, for each of ``methods``; and where: ``dask`` (a scheduler address, or ``local``
    for a LocalCluster of ``jobs`` workers), else ``jobs`` local processes (None: one per core;
    1: serially in this process)."""

    offices: int = 50
    methods: tuple[str, ...] = METHODS
    jobs: int | None = None
    include_office: bool = True
    sonar_model: str = "single"  # emulator sonar projection: single | closest
    sonar_noise_mm: float = 0.0  # emulator sonar noise std, mm
    dask: str | None = None


def scenarios(opts: SuiteOptions) -> list[Scenario]:
    """The office experiment first, then ``random_office(0..offices-1)``."""
    out = [Scenario("office", 0, False)] if opts.include_office else []
    out.extend(Scenario(f"random_office_{s}", s, True) for s in range(opts.offices))
    return out


def mission_specs(opts: SuiteOptions) -> list[MissionSpec]:
    """Every (scenario, method) mission, in scenario-then-method order."""
    return [MissionSpec(s, m, opts.sonar_model, opts.sonar_noise_mm)
            for s in scenarios(opts) for m in opts.methods]


@dataclass(slots=True)
class SuiteRun:
    """The rows of a suite in mission order, and how long it took where: ``mission_wall_s``
    (s per mission, measured on its worker, same order), ``wall_s`` for the whole suite, of
    which ``startup_s`` opening the executor (starting a LocalCluster, connecting)."""

    rows: list[dict[str, Any]]
    mission_wall_s: list[float]
    wall_s: float
    startup_s: float
    executor: str
    workers: int
    address: str | None = None


def run_suite(opts: SuiteOptions, progress: bool = True,
              runner: Callable[[MissionSpec], dict[str, Any]] = run_one) -> SuiteRun:
    """Run every mission of ``opts`` with ``runner`` (a picklable module-level function) on the
    executor ``opts`` names; raises ``ExecutorError`` if that executor cannot be opened."""
    specs = mission_specs(opts)
    rows: list[dict[str, Any] | None] = [None] * len(specs)
    walls = [math.nan] * len(specs)
    t0 = time.perf_counter()
    # one office's missions to one worker: it builds that office and its route once
    with open_executor(opts.jobs, opts.dask, chunksize=len(opts.methods)) as ex:
        startup_s = time.perf_counter() - t0
        bar = ProgressBar(len(specs)) if progress else None
        try:
            if bar is not None:
                bar.update(0)
            for n, done in enumerate(ex.map_unordered(runner, specs), start=1):
                rows[done.index] = done.result
                walls[done.index] = done.wall_s
                if bar is not None:
                    bar.update(n)
        finally:
            if bar is not None:
                bar.close()
        wall_s = time.perf_counter() - t0
    return SuiteRun([r for r in rows if r is not None], walls, wall_s, startup_s, ex.name,
                    ex.workers, ex.address)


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
        # BARN style: success over the worlds that have a route at all, beside the overall
        solvable = [r for r in mine if r.get("solvable", True)]
        ok_solvable = [r for r in ok if r.get("solvable", True)]
        out[method] = {
            "runs": len(mine),
            "errors": len(mine) - len(ran),
            "success": len(ok),
            "success_rate": len(ok) / len(mine) if mine else math.nan,
            "solvable": len(solvable),
            "success_solvable": len(ok_solvable),
            "success_rate_solvable": len(ok_solvable) / len(solvable) if solvable else math.nan,
            "outcomes": dict(Counter(str(r.get("outcome")) for r in ran)),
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
    head = ["method", "success", "success of the solvable", "runs w/ collisions (total)",
            "errors"] + [f"{label} ({unit})" for label, unit, _ in INDEXES.values()]
    body = []
    for method, s in summary.items():
        body.append([method, f"{s['success']}/{s['runs']} ({s['success_rate']:.1%})",
                     f"{s['success_solvable']}/{s['solvable']} "
                     f"({s['success_rate_solvable']:.1%})",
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


def parse_methods(text: str) -> tuple[str, ...]:
    """``dif,mean`` -> ``("dif", "mean")``; raises ``ValueError`` naming an unknown method."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in METHODS]
    if bad or not names:
        raise ValueError(f"--methods: unknown method {', '.join(bad) or repr(text)}; "
                         f"known: {', '.join(METHODS)}")
    return names


def wall_clock(run: SuiteRun) -> dict[str, Any]:
    """The machine-dependent figures of a run: where it ran and the wall times (s)."""
    n = len(run.rows)
    walls = [w for w in run.mission_wall_s if not math.isnan(w)]
    return {
        "executor": run.executor,
        "workers": run.workers,
        "address": run.address,
        "wall_s": run.wall_s,
        "startup_s": run.startup_s,
        "missions": n,
        "wall_per_mission_s": run.wall_s / n if n else math.nan,
        "worker_s_per_mission": run.wall_s * run.workers / n if n else math.nan,
        "mission_wall_s": {"median": percentile(walls, 50.0), "p5": percentile(walls, 5.0),
                           "p95": percentile(walls, 95.0), "sum": sum(walls)},
        "per_run_wall_s": run.mission_wall_s,
    }


def suite_results(opts: SuiteOptions, progress: bool = True,
                  runner: Callable[[MissionSpec], dict[str, Any]] = run_one) -> dict[str, Any]:
    """Run the suite and return the JSON-ready results: ``options``, ``summary`` and every
    run (``runs``), which the seeds determine, and under ``wall_clock`` the executor and the
    wall times, which they do not (``per_run_wall_s`` follows the order of ``runs``)."""
    run = run_suite(opts, progress, runner)
    return {
        "options": {"offices": opts.offices, "methods": list(opts.methods),
                    "include_office": opts.include_office, "sonar_model": opts.sonar_model,
                    "sonar_noise_mm": opts.sonar_noise_mm, "budget_factor": BUDGET_FACTOR,
                    "budget_min_s": BUDGET_MIN_S},
        "summary": summarize_runs(run.rows, opts.methods),
        "runs": run.rows,
        WALL_CLOCK_KEY: wall_clock(run),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; exit 0 once the figures are written (the suite passes or fails nothing),
    2 on bad options or an executor that cannot be opened."""
    ap = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.suite", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--offices", type=int, default=50, help="random offices, seeds 0..N-1")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    add_executor_arguments(ap)
    ap.add_argument("--no-office", action="store_true", help="skip the office experiment")
    ap.add_argument("--sonar-model", choices=("single", "closest"), default="single",
                    help="emulator sonar projection (default single)")
    ap.add_argument("--sonar-noise", type=float, default=0.0, metavar="MM",
                    help="emulator sonar noise std (mm)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/p2dx-suite.json"),
                    help="results JSON (default /tmp/p2dx-suite.json)")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table as Markdown")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = ap.parse_args(argv)
    if args.offices < 0:
        ap.error(f"--offices: must be >= 0, got {args.offices}")
    if args.jobs is not None and args.jobs < 1:
        ap.error(f"--jobs: must be >= 1, got {args.jobs}")
    if args.dask is not None and not args.dask.strip():
        ap.error("--dask: give a scheduler address (tcp://host:8786) or 'local'")
    try:
        methods = parse_methods(args.methods)
    except ValueError as exc:
        ap.error(str(exc))
    opts = SuiteOptions(offices=args.offices, methods=methods, jobs=args.jobs,
                        include_office=not args.no_office, sonar_model=args.sonar_model,
                        sonar_noise_mm=args.sonar_noise, dask=args.dask)
    try:
        results = suite_results(opts, progress=not args.no_progress)
    except ExecutorError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(format_table(results["summary"]))
    wc = results[WALL_CLOCK_KEY]
    where = wc["executor"] + (f" {wc['address']}" if wc["address"] else "")
    print(f"{wc['missions']} missions in {wc['wall_s']:.0f} s on {wc['workers']} worker(s), {where} "
          f"({wc['wall_per_mission_s']:.2f} s per mission); results in {args.out}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(format_markdown(results["summary"]), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
