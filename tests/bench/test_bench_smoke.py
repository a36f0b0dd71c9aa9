"""Every benchmark of `p2dx bench` (but ``serve``, tested with its own module, and the opt-in
``suite``) run once on its smallest input, and its figures checked: the keys, units and counts
the options imply, the relations between the figures (a ratio is its two medians' quotient, a
p50 is at most its p99), and the numbers the protocol fixes; `p2dx bench --quick --json` itself
on the two cheapest. Figures are not judged against targets: those live in the benchmark."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from fusion_runtime.cli.bench import BENCHES, OPT_IN

ROOT = Path(__file__).resolve().parents[2]
OWN_TESTS = {"serve"}  # tests/bench/test_serve_bench.py
QUANTILES = ("p5", "q1", "median", "q3", "p95")


def _summary(fig: dict[str, Any], unit: str, n: int) -> float:
    """Check one summarize() figure (unit, sample count, ordered finite quantiles > 0);
    return its median."""
    assert set(fig) == {*QUANTILES, "n", "unit"}
    assert fig["unit"] == unit and fig["n"] == n
    values = [fig[q] for q in QUANTILES]
    assert all(math.isfinite(v) for v in values) and values == sorted(values) and values[0] > 0
    if n == 1:
        assert len(set(values)) == 1
    return float(fig["median"])


def _latency(d: dict[str, Any], seconds: float) -> None:
    """The SIP->command figures of one real-time run of ``seconds`` at the 100 ms SIP cycle."""
    assert 0.0 < d["p50_ms"] <= d["p99_ms"] <= d["max_ms"]
    # about one SIP per 100 ms of the measured window (one either side for the edges; a
    # loaded machine oversleeps, so a little more above)
    assert round(seconds / 0.1) - 1 <= d["sips"] <= round(seconds / 0.1) + 5
    # each SIP counted is answered (a sample), missed, or the one still waiting
    assert d["sips"] - 1 <= d["samples"] + d["missed"] <= d["sips"]
    assert 0 <= d["late"] <= d["samples"]


def _fuzzy() -> None:
    from p2dx_benchmarks.fuzzy_bench import FuzzyBenchOptions, run_fuzzy_bench

    d = run_fuzzy_bench(FuzzyBenchOptions(rounds=1, ours_per_round=200, simpful_per_round=2,
                                          skfuzzy_per_round=1))
    ours = _summary(d["ours_us"], "us", 1)
    simpful = _summary(d["simpful_us"], "us", 1)
    skfuzzy = _summary(d["skfuzzy_us"], "us", 1)
    assert _summary(d["ratio_simpful"], "x", 1) == pytest.approx(simpful / ours, rel=1e-12)
    assert _summary(d["ratio_skfuzzy"], "x", 1) == pytest.approx(skfuzzy / ours, rel=1e-12)
    assert d["equivalence_checked"] == 2  # every simpful evaluation: 1 round x 2
    assert 0.0 <= d["equivalence_max_abs_diff"] <= 1e-9 and d["equivalent"] is True


def _cycle() -> None:
    from p2dx_benchmarks.cycle_bench import CycleBenchOptions, run_cycle_bench

    d = run_cycle_bench(CycleBenchOptions(rounds=1, cycles=100, paced_cycles=5))
    p50, p99 = _summary(d["p50_us"], "us", 1), _summary(d["p99_us"], "us", 1)
    assert p50 <= p99 <= _summary(d["max_us"], "us", 1)
    assert d["cycles_per_round"] == 100 and d["paced_cycles"] == 5
    assert 0.0 < d["paced_p50_us"] <= d["paced_p99_us"]


def _codec() -> None:
    from p2dx_benchmarks.codec_bench import CodecBenchOptions, run_codec_bench

    d = run_codec_bench(CodecBenchOptions(rounds=1, sips=100, commands=200))
    _summary(d["sips_per_s"], "SIP/s", 1)
    _summary(d["commands_per_s"], "cmd/s", 1)
    # a full AMRISim-style SIP with N sonar readings is 41 + 3N bytes (ARCOS.md 4.1)
    assert d["sonar_per_sip"] == 5 and d["sip_bytes"] == 41 + 3 * 5


def _latency_bench() -> None:
    from p2dx_benchmarks.latency_bench import LatencyBenchOptions, run_latency_bench

    d = run_latency_bench(LatencyBenchOptions(seconds=1.0))
    _latency(d, 1.0)
    assert "9.4 ms" in d["context"]  # a 9-byte VEL at 9600 baud (ARCOS.md 7)


def _loop() -> None:
    from p2dx_benchmarks.loop_bench import LoopBenchOptions, run_loop_bench

    d = run_loop_bench(LoopBenchOptions(seconds=1.0, floor_samples=5))
    _latency(d, 1.0)
    assert 0.0 < d["compute_p50_us"] <= d["compute_p99_us"]
    assert d["outcome"] == "timeout"  # the 1 s cap ends the mission, not the goal
    assert abs(d["cycles"] - 11) <= 1  # cycles at t = 0.0, 0.1, ..., 1.0 s
    assert d["telemetry_dropped"] == 0
    floor = d["floor"]
    assert floor["paced_samples"] == 5 and floor["period_s"] == 0.1
    assert 0.0 < floor["warm_p50_us"] <= floor["warm_p99_us"]
    assert 0.0 < floor["paced_p50_us"] <= floor["paced_p99_us"]


def _localization() -> None:
    from p2dx_benchmarks.loop_bench import LoopBenchOptions, run_loop_bench

    d = run_loop_bench(LoopBenchOptions(seconds=3.0, floor_samples=5, localize=True))
    _latency(d, 3.0)
    assert "sonar localization on the map" in d["listeners"]
    assert d["outcome"] == "timeout" and d["telemetry_dropped"] == 0
    loc = d["localization"]
    assert loc["source"] == "mcl" and loc["particles"] >= 200
    # 3 s at up to 300 mm/s: a few updates, each 200 mm of travel or 20 degrees of turn
    assert loc["updates"] >= 1
    assert 0.0 < loc["update_ms_p50"] <= loc["update_ms_p99"] <= loc["update_ms_max"]


def _mission() -> None:
    from p2dx_benchmarks.mission_bench import MissionBenchOptions, run_mission_bench

    d = run_mission_bench(MissionBenchOptions(world="corridor", goal_mm=(2000.0, 0.0),
                                              repeats=1, max_robot_s=20.0))
    assert d["world"] == "corridor" and d["goal_reached"] is True
    robot_s = _summary(d["robot_s"], "s", 1)
    wall_s = _summary(d["wall_s"], "s", 1)
    # 2 m at no more than AMRISim's TransVelMax 3000 mm/s (ARCOS.md 6.4), within the cap
    assert 2000.0 / 3000.0 <= robot_s <= 20.0
    assert _summary(d["speedup"], "x real time", 1) == pytest.approx(robot_s / wall_s, rel=1e-9)
    two = _summary(d["two_process_speedup"], "x real time", 1)
    batch = _summary(d["batch_speedup"], "x real time", 1)
    _summary(d["loop_speedup"], "x real time", 1)
    _summary(d["batch_missions_per_core_s"], "missions/core-s", 1)
    assert _summary(d["batch_vs_two_process"], "x", 1) == pytest.approx(batch / two, rel=1e-9)


def _emulator() -> None:
    from p2dx_benchmarks.emulator_bench import EmulatorBenchOptions, run_emulator_bench

    d = run_emulator_bench(EmulatorBenchOptions(sim_seconds=0.5, amroffice_seconds=0.5,
                                                reference_seconds=0.3, repeats=1))
    unit = "ms per simulated s"
    blocks = _summary(d["cost_ms_per_sim_s"], unit, 1)
    steps = _summary(d["step_by_step_ms_per_sim_s"], unit, 1)
    brute = _summary(d["reference_ms_per_sim_s"], unit, 1)
    assert d["ratio_steps_blocks"] == pytest.approx(steps / blocks, rel=1e-12)
    assert d["ratio_before_after"] == pytest.approx(brute / blocks, rel=1e-12)
    assert d["speedup_alone"] == pytest.approx(1000.0 / blocks, rel=1e-12)
    assert "amroffice" in d


def _fleet() -> None:
    from p2dx_benchmarks.fleet_bench import FleetBenchOptions, run_fleet_bench

    d = run_fleet_bench(FleetBenchOptions(sizes=(1,), fleet_max=1, seconds=1.0))
    assert [s["n"] for s in d["stages"]] == [1]
    stage = d["stages"][0]
    assert stage["error"] == ""
    _latency(stage, 1.0)
    assert stage["late_fraction"] == (stage["late"] + stage["missed"]) / stage["sips"]
    assert stage["passed"] is (stage["late_fraction"] < 0.005)
    assert d["largest_passing_n"] == (1 if stage["passed"] else 0)
    assert d["seconds_per_stage"] == 1.0
    assert d["late_rule"] == "SIP->command > 100 ms or missed cycle; pass < 0.5 %"


def _memory() -> None:
    from p2dx_benchmarks.memory_bench import MemoryBenchOptions, run_memory_bench

    d = run_memory_bench(MemoryBenchOptions(seconds=1.0))
    assert d["seconds"] == 1.0 and d["telemetry"] is True
    # peak RSS of two CPython processes with numpy loaded: tens of MB, not bytes nor GB
    for key in ("run_peak_mb", "sim_peak_mb"):
        assert 10.0 < d[key] < 2000.0, (key, d[key])


def _foxglove() -> None:
    from p2dx_benchmarks.foxglove_bench import FoxgloveBenchOptions, run_foxglove_bench

    d = run_foxglove_bench(FoxgloveBenchOptions(rounds=1, cycles=60))
    if "error" in d:
        assert d == {"error": "foxglove-sdk not installed (the viz extra)"}
        return
    assert d["cycles"] == 60 and d["dropped"] == 0
    median = _summary(d["loop_us"], "us", 60)  # one sample per cycle handed over
    assert d["loop_p50_us"] == median and median <= d["loop_p99_us"]
    _summary(d["worker_us"], "us", 1)  # one drain per round


def _route() -> None:
    from p2dx_benchmarks.route_bench import RouteBenchOptions, run_route_bench
    from p2dx_maps.worlds import load_world

    d = run_route_bench(RouteBenchOptions(map_path="office", repeats=1))
    office = load_world("office")
    assert d["map"] == office.name and d["segments"] == len(office.segments)
    assert d["goals"] >= 1 and d["routes"] + d["unreachable"] == d["goals"]
    assert d["unreachable"] == 0  # every place of the office can be reached
    assert isinstance(d["grid_cells"], int) and d["grid_cells"] > 0
    _summary(d["build_s"], "s", 1)
    _summary(d["plan_s"], "s", d["goals"])  # one plan per goal


SMALLEST: dict[str, Callable[[], None]] = {
    "fuzzy": _fuzzy,
    "cycle": _cycle,
    "codec": _codec,
    "latency": _latency_bench,
    "loop": _loop,
    "localization": _localization,
    "mission": _mission,
    "emulator": _emulator,
    "fleet": _fleet,
    "memory": _memory,
    "foxglove": _foxglove,
    "route": _route,
}


def test_every_benchmark_is_covered() -> None:
    assert set(SMALLEST) == set(BENCHES) - OWN_TESTS - OPT_IN


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", list(SMALLEST))
def test_smallest_run_has_consistent_figures(name: str) -> None:
    SMALLEST[name]()


@pytest.mark.timeout(120)
def test_quick_json_of_the_cheapest() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli", "bench", "--quick", "--json",
         "--only", "codec,route"],
        cwd=ROOT, capture_output=True, text=True, timeout=100,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert set(data) == {"quick", "machine", "codec", "route"}
    assert data["quick"] is True and set(data["machine"]) == {"python", "cpus", "platform"}
    codec, route = data["codec"], data["route"]
    assert "error" not in codec and "error" not in route
    _summary(codec["sips_per_s"], "SIP/s", 3)  # the quick plan: 3 rounds
    _summary(codec["commands_per_s"], "cmd/s", 3)
    assert codec["sip_bytes"] == 41 + 3 * codec["sonar_per_sip"]
    _summary(route["build_s"], "s", 2)  # the quick plan: 2 constructions
    assert route["routes"] + route["unreachable"] == route["goals"]
    for fig in (codec, route):
        assert 0.0 < fig["bench_wall_s"] < 100.0


def test_unknown_only_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli", "bench", "--only", "nope"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "--only: unknown benchmark nope" in proc.stderr
