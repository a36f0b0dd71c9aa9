"""`p2dx bench [--quick] [--json] [--only NAME[,NAME]] [--fleet-max N] [--suite [--jobs N]
[--dask ADDRESS|local]]`: runs the benchmarks side by side in one process and prints a table or
one JSON object."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fusion_runtime.cli.errors import UsageError

__all__ = ["BENCHES", "BenchPlan", "add_bench_parser", "run_benches", "cmd_bench"]


@dataclass(frozen=True, slots=True)
class BenchPlan:
    """How much work each benchmark does: ``quick`` (< 60 s in all) or full."""

    quick: bool
    fleet_max: int
    suite_jobs: int | None = None  # the suite's local processes (None: one per core)
    suite_dask: str | None = None  # the suite's Dask scheduler address, or "local"


def _fuzzy(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.fuzzy_bench import FuzzyBenchOptions, run_fuzzy_bench

    return run_fuzzy_bench(FuzzyBenchOptions(rounds=3) if plan.quick else FuzzyBenchOptions())


def _cycle(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.cycle_bench import CycleBenchOptions, run_cycle_bench

    return run_cycle_bench(CycleBenchOptions(rounds=3, paced_cycles=20) if plan.quick
                           else CycleBenchOptions())


def _codec(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.codec_bench import CodecBenchOptions, run_codec_bench

    return run_codec_bench(CodecBenchOptions(rounds=3) if plan.quick else CodecBenchOptions())


def _latency(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.latency_bench import LatencyBenchOptions, run_latency_bench

    return run_latency_bench(LatencyBenchOptions(seconds=3.0 if plan.quick else 20.0))


def _loop(plan: BenchPlan, localize: bool = False) -> dict[str, Any]:
    from p2dx_benchmarks.loop_bench import LoopBenchOptions, run_loop_bench

    # localized: the whole office mission (about 56 s), for more updates than 30 s has
    seconds = 4.0 if plan.quick else (90.0 if localize else 30.0)
    return run_loop_bench(LoopBenchOptions(seconds=seconds,
                                           floor_samples=20 if plan.quick else 300,
                                           localize=localize))


def _localization(plan: BenchPlan) -> dict[str, Any]:
    return _loop(plan, localize=True)


def _serve(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.serve_bench import ServeBenchOptions, run_serve_bench

    if plan.quick:
        return run_serve_bench(ServeBenchOptions(navigate_s=4.0, idle_s=2.0, teleop_s=2.0, preempt_s=3.0,
                                                 floor_samples=20))
    return run_serve_bench(ServeBenchOptions())


def _serve_ros2(plan: BenchPlan) -> dict[str, Any]:
    """``serve`` with the service also a ROS 2 node and an rclpy subscriber to everything it
    publishes (about 70 s; quick about 25 s). Needs the ros2 extra."""
    from p2dx_benchmarks.serve_bench import ServeBenchOptions, run_serve_bench

    if plan.quick:
        return run_serve_bench(ServeBenchOptions(navigate_s=4.0, idle_s=2.0, teleop_s=2.0, preempt_s=3.0,
                                                 floor_samples=20, ros2=True))
    return run_serve_bench(ServeBenchOptions(ros2=True))


def _mission(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.mission_bench import MissionBenchOptions, run_mission_bench

    if plan.quick:
        return run_mission_bench(MissionBenchOptions(
            world="corridor", goal_mm=(5000.0, 0.0), repeats=1, max_robot_s=60.0))
    return run_mission_bench(MissionBenchOptions())


def _fleet(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.fleet_bench import FleetBenchOptions, run_fleet_bench

    if plan.quick:
        return run_fleet_bench(FleetBenchOptions(sizes=(2,), fleet_max=2, seconds=3.0))
    return run_fleet_bench(FleetBenchOptions(fleet_max=plan.fleet_max))


def _memory(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.memory_bench import MemoryBenchOptions, run_memory_bench

    return run_memory_bench(MemoryBenchOptions(seconds=3.0 if plan.quick else 8.0))


def _emulator(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.emulator_bench import EmulatorBenchOptions, run_emulator_bench

    opts = (EmulatorBenchOptions(sim_seconds=5.0, amroffice_seconds=5.0, reference_seconds=2.0,
                                 repeats=2) if plan.quick else EmulatorBenchOptions())
    return run_emulator_bench(opts)


def _foxglove(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.foxglove_bench import FoxgloveBenchOptions, run_foxglove_bench

    return run_foxglove_bench(FoxgloveBenchOptions(rounds=2, cycles=300) if plan.quick
                              else FoxgloveBenchOptions())


def _route(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.route_bench import RouteBenchOptions, run_route_bench

    return run_route_bench(RouteBenchOptions(repeats=2 if plan.quick else 7))


def _suite(plan: BenchPlan) -> dict[str, Any]:
    from p2dx_benchmarks.executors import ExecutorError
    from p2dx_benchmarks.suite import METHODS, WALL_CLOCK_KEY, SuiteOptions, suite_results

    opts = SuiteOptions(methods=METHODS, jobs=plan.suite_jobs, dask=plan.suite_dask)
    if plan.quick:
        opts = dataclasses.replace(opts, offices=3, methods=("dif", "mean"))
    try:
        res = suite_results(opts, progress=False)
    except ExecutorError as exc:
        raise UsageError(str(exc)) from None
    # the per-mission rows belong in `python -m p2dx_benchmarks.suite --out`
    del res["runs"]
    del res[WALL_CLOCK_KEY]["per_run_wall_s"]
    return res


#: name -> runner, in the order the issue lists the figures.
BENCHES: dict[str, Callable[[BenchPlan], dict[str, Any]]] = {
    "fuzzy": _fuzzy,
    "cycle": _cycle,
    "codec": _codec,
    "latency": _latency,
    "loop": _loop,
    "localization": _localization,
    "serve": _serve,
    "serve_ros2": _serve_ros2,
    "mission": _mission,
    "emulator": _emulator,
    "fleet": _fleet,
    "memory": _memory,
    "foxglove": _foxglove,
    "route": _route,
    "suite": _suite,
}

#: run only when named (`--only suite` or `--suite`): minutes of missions, not a speed figure;
#: `--only serve_ros2`: about 70 s more, and it needs the ros2 extra (rclpy).
OPT_IN: frozenset[str] = frozenset({"suite", "serve_ros2"})


def run_benches(names: list[str], plan: BenchPlan,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the named benchmarks; a benchmark that fails yields ``{"error": ...}`` in its slot."""
    out: dict[str, Any] = {
        "quick": plan.quick,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform()},
    }
    for name in names:
        if progress is not None:
            progress(name)
        t0 = time.perf_counter()
        try:
            fig = BENCHES[name](plan)
        except UsageError:
            raise
        except Exception as exc:  # a broken benchmark must not hide the other figures
            fig = {"error": f"{type(exc).__name__}: {exc}"}
        fig["bench_wall_s"] = time.perf_counter() - t0
        out[name] = fig
    return out


def _med(d: dict[str, Any], key: str, fmt: str = ".3g") -> str:
    f = d.get(key)
    if not isinstance(f, dict):
        return "n/a"
    return f"{format(f['median'], fmt)} [{format(f['p5'], fmt)}..{format(f['p95'], fmt)}] {f['unit']}"


def _num(value: Any, fmt: str = ".3g") -> str:
    if isinstance(value, (int, float)) and not (isinstance(value, float) and math.isnan(value)):
        return format(value, fmt)
    return "n/a"


def _floor(d: dict[str, Any], key: str) -> Any:
    floor = d.get("floor")
    return floor.get(key) if isinstance(floor, dict) else None


def _suite_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [(f"suite {m}: success / runs w/ collisions",
             f"{s['success']}/{s['runs']} / {s['runs_with_collisions']}")
            for m, s in d.get("summary", {}).items()]
    wc = d.get("wall_clock", {})
    rows.append(("suite wall time (executor, workers)",
                 f"{_num(wc.get('wall_s'))} s ({wc.get('executor')}, {wc.get('workers')}), "
                 f"{_num(wc.get('wall_per_mission_s'))} s per mission"))
    return rows


def _stepping_row(d: dict[str, Any]) -> list[tuple[str, str]]:
    """The emulator stepped one physics step at a time, in the same run, and the ratio."""
    return [("  step by step, same run / ratio",
             f"{_med(d, 'step_by_step_ms_per_sim_s')} / "
             f"{_num(d.get('ratio_steps_blocks'), '.2f')} x")]


def _amroffice_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    if "skipped" in d:
        return [("emulator cost AMROffice.map", f"skipped: {d['skipped']}")]
    return [
        ("emulator cost AMROffice.map (target <= 2 ms)", _med(d, "cost_ms_per_sim_s")),
        *_stepping_row(d),
        ("  brute-force geometry, same run / ratio",
         f"{_med(d, 'reference_ms_per_sim_s')} / {_num(d.get('ratio_before_after'), '.1f')} x"),
    ]


def _serve_window(w: dict[str, Any], target_ms: float | None = None,
                  target_us: float | None = None) -> tuple[str, str]:
    """One window's SIP->command and compute: p50 / p99, n, range, and the targets met."""
    lat, comp = w.get("latency", {}), w.get("compute", {})

    def met(value: Any, target: float | None) -> str:
        if target is None or not isinstance(value, (int, float)) or math.isnan(value):
            return ""
        return ", target met" if value <= target else ", target NOT met"

    return (f"{_num(lat.get('p50_ms'))} / {_num(lat.get('p99_ms'))} ms "
            f"(n {lat.get('n')}, range {_num(lat.get('min_ms'))}..{_num(lat.get('max_ms'))}"
            f"{met(lat.get('p99_ms'), target_ms)})",
            f"{_num(comp.get('p50_us'))} / {_num(comp.get('p99_us'))} µs "
            f"(n {comp.get('n')}, range {_num(comp.get('min_us'))}..{_num(comp.get('max_us'))}"
            f"{met(comp.get('p99_us'), target_us)})")


def _serve_rows(d: dict[str, Any], name: str = "serve") -> list[tuple[str, str]]:
    windows = d.get("windows", {})
    t = d.get("targets", {})
    nav_lat, nav_comp = _serve_window(windows.get("navigate", {}), t.get("p99_ms"),
                                      t.get("compute_p99_us"))
    rows = [(f"{name} navigate: SIP->command p50 / p99 (target p99 <= 2 ms)", nav_lat),
            (f"{name} navigate: compute p50 / p99 (target p99 <= 500 µs)", nav_comp)]
    for window in ("idle", "teleop", "preempt"):
        if window in windows:
            lat, comp = _serve_window(windows[window])
            rows.append((f"  {window}: SIP->command p50 / p99", lat))
            rows.append((f"  {window}: compute p50 / p99", comp))
    nav = windows.get("navigate", {})
    goals = d.get("goals", {})
    health = d.get("health", {})
    rows += [
        ("  navigate cycles (other mode) / goals sent",
         f"{nav.get('cycles_in_mode')} ({nav.get('cycles_other_mode')}) / {goals.get('sent')} "
         f"{goals.get('outcomes')}"),
        ("  client received, telemetry dropped",
         f"{sum(d.get('samples_received', {}).values())} samples, "
         f"dropped {d.get('telemetry_dropped')}, missed SIPs {d.get('missed')}"),
        ("  published health, all modes, p50 / p99",
         f"{_num(health.get('cycle_p50_us'))} / {_num(health.get('cycle_p99_us'))} µs"),
        ("  machine floor paced, p50 / p99",
         f"{_num(_floor(d, 'paced_p50_us'))} / {_num(_floor(d, 'paced_p99_us'))} µs"),
    ]
    return rows


def _serve_ros2_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    """``serve``'s rows, then what the ROS 2 subscriber received and what the node dropped."""
    ros = d.get("ros2", {})
    rx = ros.get("received", {})
    lo, hi = ros.get("ranges_min_max", [None, None])
    nav = ros.get("windows", {}).get("navigate", {})
    delay = nav.get("pose_delay", {})
    return [
        *_serve_rows(d, "serve_ros2"),
        ("  ROS received: pose / cloud / battery",
         f"{rx.get('pose')} / {rx.get('sonar_pointcloud2')} / {rx.get('battery_voltage')}"),
        ("  ROS received: range_N (min..max) / diag",
         f"{lo}..{hi} / {rx.get('/diagnostics')}, motors_state {rx.get('motors_state')}, "
         f"map {rx.get('map')}; {ros.get('received_total')} in all"),
        ("  ROS navigate pose delay p50 / p99",
         f"{_num(delay.get('p50_ms'))} / {_num(delay.get('p99_ms'))} ms (n {delay.get('n')})"),
        ("  ROS dropped (node / health), errors",
         f"{ros.get('ros_dropped')} / {ros.get('health_ros_dropped')}, publish errors "
         f"{ros.get('publish_errors')}, first pose after {_num(ros.get('first_pose_s'))} s"),
    ]


def _loop_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("whole loop: SIP->command p50 / p99 (target p99 <= 2 ms)",
         f"{_num(d.get('p50_ms'))} / {_num(d.get('p99_ms'))} ms over {d.get('samples')} cycles"),
        ("whole loop: compute p50 / p99 (target p99 <= 500 µs)",
         f"{_num(d.get('compute_p50_us'))} / {_num(d.get('compute_p99_us'))} µs, "
         f"missed {d.get('missed')}, telemetry dropped {d.get('telemetry_dropped')}"),
        ("  with", str(d.get("listeners"))),
    ]
    loc = d.get("localization")
    if isinstance(loc, dict):
        rows.append(("localization update p50 / p99 / max (target p99 <= 5 ms)",
                     f"{_num(loc.get('update_ms_p50'))} / {_num(loc.get('update_ms_p99'))} / "
                     f"{_num(loc.get('update_ms_max'))} ms over {loc.get('updates')} updates, "
                     f"{loc.get('particles')} particles now"))
        rows.append(("  its CPU (this thread) p50 / p99",
                     f"{_num(loc.get('update_cpu_ms_p50'))} / "
                     f"{_num(loc.get('update_cpu_ms_p99'))} ms"))
    rows += [
        ("machine floor: fixed work back to back, p50 / p99",
         f"{_num(_floor(d, 'warm_p50_us'))} / {_num(_floor(d, 'warm_p99_us'))} µs"),
        ("  the same once per 100 ms, p50 / p99",
         f"{_num(_floor(d, 'paced_p50_us'))} / {_num(_floor(d, 'paced_p99_us'))} µs"),
    ]
    return rows


_ROWS: dict[str, Callable[[dict[str, Any]], list[tuple[str, str]]]] = {
    "fuzzy": lambda d: [
        ("fuzzy ours (R1..R4)", _med(d, "ours_us")),
        ("fuzzy simpful", _med(d, "simpful_us")),
        ("fuzzy skfuzzy", _med(d, "skfuzzy_us")),
        ("ratio simpful/ours (target >= 200)", _med(d, "ratio_simpful", ".0f")),
        ("ratio skfuzzy/ours (target >= 2000)", _med(d, "ratio_skfuzzy", ".0f")),
        ("equal to simpful within 1e-9",
         f"{d.get('equivalent')} ({d.get('equivalence_checked')} inputs, max diff "
         f"{_num(d.get('equivalence_max_abs_diff'), '.1e')})"),
    ],
    "cycle": lambda d: [
        ("control cycle p50", _med(d, "p50_us")),
        ("control cycle p99 (target <= 300 us)", _med(d, "p99_us")),
        ("  one step per 100 ms, p50 / p99",
         f"{_num(d.get('paced_p50_us'))} / {_num(d.get('paced_p99_us'))} us over "
         f"{d.get('paced_cycles')} cycles"),
    ],
    "codec": lambda d: [
        (f"SIPs decoded ({d.get('sonar_per_sip')} sonar) (target >= 1e5)", _med(d, "sips_per_s")),
        ("commands encoded", _med(d, "commands_per_s")),
    ],
    "latency": lambda d: [
        ("SIP->command p50 (pty)", f"{_num(d.get('p50_ms'))} ms"),
        ("SIP->command p99 (target <= 2 ms)",
         f"{_num(d.get('p99_ms'))} ms over {d.get('samples')} cycles, missed {d.get('missed')}"),
        ("context", str(d.get("context"))),
    ],
    "loop": _loop_rows,
    "localization": _loop_rows,
    "serve": _serve_rows,
    "serve_ros2": _serve_ros2_rows,
    "mission": lambda d: [
        (f"lockstep mission {d.get('world')} (target >= 100x)", _med(d, "speedup")),
        ("  runtime loop alone (emulator thread)", _med(d, "loop_speedup")),
        ("  emulator in its own process (p2dx sim)", _med(d, "two_process_speedup")),
        ("batch path, as the suite runs (>= 500x)", _med(d, "batch_speedup")),
        ("  batch missions per core-second", _med(d, "batch_missions_per_core_s")),
        ("  batch / two-process, side by side", _med(d, "batch_vs_two_process")),
        ("mission robot time / goal reached", f"{_med(d, 'robot_s')} / {d.get('goal_reached')}"),
    ],
    "emulator": lambda d: [
        ("emulator cost office (target <= 0.5 ms)", _med(d, "cost_ms_per_sim_s")),
        *_stepping_row(d),
        ("  brute-force geometry, same run / ratio",
         f"{_med(d, 'reference_ms_per_sim_s')} / {_num(d.get('ratio_before_after'), '.1f')} x"),
        ("emulator alone x real time", _num(d.get("speedup_alone"), ".0f")),
        *_amroffice_rows(d.get("amroffice", {})),
    ],
    "fleet": lambda d: [
        ("fleet: largest N with < 0.5 % late", str(d.get("largest_passing_n"))),
        *[(f"  N={s['n']}", f"{'pass' if s['passed'] else 'FAIL'} late {s['late_fraction']:.2%}"
           f" p99 {_num(s['p99_ms'])} ms {s['error']}") for s in d.get("stages", [])],
    ],
    "memory": lambda d: [
        ("peak RSS p2dx run (target < 120 MB)", f"{_num(d.get('run_peak_mb'), '.1f')} MB"),
        ("peak RSS p2dx sim", f"{_num(d.get('sim_peak_mb'), '.1f')} MB"),
    ],
    "foxglove": lambda d: [
        ("foxglove view: loop thread p50 per cycle", f"{_num(d.get('loop_p50_us'))} us"),
        ("foxglove view: loop p99 (target < 100 us)",
         f"{_num(d.get('loop_p99_us'))} us over {d.get('cycles')} cycles, dropped {d.get('dropped')}"),
        ("  worker thread (off the loop) per cycle", _med(d, "worker_us")),
    ],
    "route": lambda d: [
        (f"route planner build, {d.get('map')} ({d.get('segments')} segments, "
         f"{d.get('grid_cells')} cells) (target < 1 s)", _med(d, "build_s")),
        (f"  one route ({d.get('routes')} of {d.get('goals')} goals routed)", _med(d, "plan_s")),
    ],
    "suite": _suite_rows,
}


def format_table(results: dict[str, Any]) -> str:
    """The readable table: one line per figure, median [p5..p95] unit."""
    lines = [f"p2dx bench ({'quick' if results.get('quick') else 'full'}; "
             f"{results['machine']['cpus']} CPUs, Python {results['machine']['python']})"]
    for name, rows in _ROWS.items():
        d = results.get(name)
        if d is None:
            continue
        if "error" in d:
            lines.append(f"{name:44s} ERROR {d['error']}")
            continue
        lines.extend(f"{label:44s} {value}" for label, value in rows(d))
    return "\n".join(lines)


def _parse_only(text: str | None) -> list[str]:
    if not text:
        return [n for n in BENCHES if n not in OPT_IN]
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in BENCHES]
    if bad or not names:
        what = ", ".join(bad) if bad else repr(text)
        raise UsageError(f"--only: unknown benchmark {what}; known: {', '.join(BENCHES)}")
    return names


_FLEET_MAX = 60  # the largest fleet the full fleet benchmark tries


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmarks and print them; exit 0 (figures, not pass/fail), 2 on bad options."""
    names = _parse_only(args.only)
    if args.suite and "suite" not in names:
        names.append("suite")
    if args.fleet_max is not None and args.fleet_max < 1:
        raise UsageError(f"--fleet-max: must be >= 1, got {args.fleet_max}")
    if args.fleet_max is not None and args.quick:
        raise UsageError("--fleet-max: --quick runs a fleet of 2 only; give one or the other")
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs: must be >= 1, got {args.jobs}")
    if (args.jobs is not None or args.dask is not None) and "suite" not in names:
        raise UsageError("--jobs and --dask apply to the suite: add --suite (or --only suite)")
    plan = BenchPlan(quick=args.quick, fleet_max=args.fleet_max or _FLEET_MAX,
                     suite_jobs=args.jobs,
                     suite_dask=args.dask)

    def _progress(name: str) -> None:
        print(f"p2dx bench: {name} ...", file=sys.stderr, flush=True)

    results = run_benches(names, plan, _progress)
    if args.json:
        print(json.dumps(results, allow_nan=True))
    else:
        print(format_table(results))
    return 0


def add_bench_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``bench`` subcommand to a ``p2dx`` subparsers object."""
    p = sub.add_parser("bench", help="benchmark figures (fuzzy, cycle, codec, latency, ...)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions, fleet N=2 (< 60 s)")
    p.add_argument("--json", action="store_true", help="one JSON object with every figure")
    p.add_argument("--only", metavar="NAME[,NAME]", help=f"subset of: {', '.join(BENCHES)}")
    p.add_argument("--fleet-max", type=int, default=None, metavar="N",
                   help=f"largest fleet size tried (default {_FLEET_MAX}; not with --quick)")
    p.add_argument("--suite", action="store_true",
                   help="also run the fusion-method scenario suite (minutes; quick: 3 offices)")
    from p2dx_benchmarks.executors import add_executor_arguments

    add_executor_arguments(p, "suite: ")
    p.set_defaults(func=cmd_bench)
