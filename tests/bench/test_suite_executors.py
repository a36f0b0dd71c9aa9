"""The suite's executors map one function over the missions and the suite puts the results back
in order: serial, local processes and a Dask LocalCluster give the same results, and the JSON
keeps everything the machine decides under one ``wall_clock`` key. Missions are a stub here;
tests/bench/test_suite_determinism.py runs real ones."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from p2dx_benchmarks.executors import (
    ExecutorError,
    ProcessExecutor,
    SerialExecutor,
    open_executor,
)
from p2dx_benchmarks.suite import WALL_CLOCK_KEY, SuiteOptions, mission_specs, suite_results
from tests.support.suite_stub import fake_mission

ROOT = Path(__file__).resolve().parents[2]
OPTS = SuiteOptions(offices=5, methods=("dif", "mean", "winner"))


def _without_wall_clock(results: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in results.items() if k != WALL_CLOCK_KEY}


def test_open_executor_picks_serial_processes_or_dask() -> None:
    with open_executor(jobs=1) as ex:
        assert isinstance(ex, SerialExecutor)
    with open_executor(jobs=3) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.workers == 3


@pytest.mark.parametrize("jobs", [1, 2])
def test_local_executors_yield_every_index_once(jobs: int) -> None:
    items = [7, 3, 9, 1, 5, 8]
    with open_executor(jobs=jobs) as ex:
        done = list(ex.map_unordered(math.factorial, items))
    assert sorted(d.index for d in done) == list(range(len(items)))
    assert all(d.result == math.factorial(items[d.index]) for d in done)
    assert all(d.wall_s >= 0.0 for d in done)


def _worker_pid(_: int) -> int:
    import os

    return os.getpid()


def test_a_chunk_of_consecutive_calls_goes_to_one_worker() -> None:
    # one office's missions (here 3 per chunk) share the worker that builds that office
    with open_executor(jobs=2, chunksize=3) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.chunksize == 3
        done = sorted(ex.map_unordered(_worker_pid, list(range(12))), key=lambda d: d.index)
    assert [d.index for d in done] == list(range(12))
    pids = [d.result for d in done]
    assert all(len(set(pids[k:k + 3])) == 1 for k in range(0, 12, 3))


def test_suite_rows_are_in_mission_order_with_wall_times_apart() -> None:
    res = suite_results(OPTS, progress=False, runner=fake_mission)
    specs = mission_specs(OPTS)
    assert [(r["scenario"], r["method"]) for r in res["runs"]] == [
        (s.scenario.name, s.method) for s in specs]
    assert "wall_s" not in json.dumps(_without_wall_clock(res))
    wc = res[WALL_CLOCK_KEY]
    assert wc["executor"] == "processes" or wc["workers"] == 1
    assert wc["missions"] == len(specs) == len(wc["per_run_wall_s"])
    assert json.loads(json.dumps(res["options"])) == res["options"]
    assert "jobs" not in res["options"]


@pytest.mark.timeout(120)  # starts a 2-worker LocalCluster
def test_serial_processes_and_dask_local_agree_on_a_stub_suite() -> None:
    serial = suite_results(SuiteOptions(offices=5, methods=OPTS.methods, jobs=1), False,
                           fake_mission)
    procs = suite_results(SuiteOptions(offices=5, methods=OPTS.methods, jobs=2), False,
                          fake_mission)
    dask = suite_results(SuiteOptions(offices=5, methods=OPTS.methods, jobs=2, dask="local"),
                         False, fake_mission)
    assert serial[WALL_CLOCK_KEY]["executor"] == "serial"
    assert procs[WALL_CLOCK_KEY]["executor"] == "processes"
    assert dask[WALL_CLOCK_KEY]["executor"] == "dask"
    assert dask[WALL_CLOCK_KEY]["workers"] == 2
    assert dask[WALL_CLOCK_KEY]["address"].startswith("tcp://127.0.0.1:")
    assert json.dumps(_without_wall_clock(serial)) == json.dumps(_without_wall_clock(procs))
    assert json.dumps(_without_wall_clock(serial)) == json.dumps(_without_wall_clock(dask))


def test_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler"), \
            open_executor(dask="tcp://127.0.0.1:1", connect_timeout_s=0.5):
        pass
    with pytest.raises(ExecutorError, match="--dask nonsense::x"), \
            open_executor(dask="nonsense::x", connect_timeout_s=0.5):
        pass


@pytest.mark.parametrize("argv, message", [
    (["--jobs", "0"], "--jobs: must be >= 1"),
    (["--offices", "-1"], "--offices: must be >= 0"),
    (["--dask", " "], "--dask: give a scheduler address"),
])
def test_suite_cli_rejects_bad_options_with_exit_2(argv: list[str], message: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "p2dx_benchmarks.suite", *argv, "--out", "/dev/null"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bench_cli_wants_the_suite_for_jobs_and_dask() -> None:
    proc = subprocess.run([sys.executable, "-m", "fusion_runtime.cli", "bench", "--only", "codec",
                           "--dask", "local"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "--jobs and --dask apply to the suite" in proc.stderr
