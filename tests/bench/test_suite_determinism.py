"""The same seeds give the same suite results serially, on two local processes and on a
2-worker Dask LocalCluster: real missions, through the emulator on the batch link. Only the
``wall_clock`` part of the results may differ."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import pytest

from p2dx_benchmarks.suite import WALL_CLOCK_KEY, SuiteOptions, suite_results


def _seeded(results: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in results.items() if k != WALL_CLOCK_KEY}, sort_keys=True)


@pytest.mark.timeout(300)  # 12 lockstep missions and a LocalCluster, on a loaded 2-core machine
def test_serial_processes_and_dask_give_the_same_table() -> None:
    # the office and one random office, a method that reaches the goal and one that stalls
    base = SuiteOptions(offices=1, methods=("dif", "mean"), include_office=True)
    runs = {
        "serial": suite_results(replace(base, jobs=1), progress=False),
        "processes": suite_results(replace(base, jobs=2), progress=False),
        "dask": suite_results(replace(base, jobs=2, dask="local"), progress=False),
    }
    for name, res in runs.items():
        assert res[WALL_CLOCK_KEY]["executor"] == name
        assert not [r for r in res["runs"] if "error" in r], res["runs"]
    serial = runs["serial"]
    assert [(r["scenario"], r["method"]) for r in serial["runs"]] == [
        ("office", "dif"), ("office", "mean"), ("random_office_0", "dif"),
        ("random_office_0", "mean")]
    assert serial["summary"]["dif"]["goal_reached"] == 2  # the missions really drove
    for name in ("processes", "dask"):
        for a, b in zip(serial["runs"], runs[name]["runs"], strict=True):
            assert a == b, f"{name}: {a} != {b}"
        assert _seeded(runs[name]) == _seeded(serial), name
