"""The Foxglove view's cost figure in `p2dx bench`: measured, and the loop's share small."""

from __future__ import annotations

import pytest

from p2dx_benchmarks.foxglove_bench import FoxgloveBenchOptions, run_foxglove_bench

pytest.importorskip("foxglove")


def test_foxglove_bench_reports_loop_and_worker_cost() -> None:
    d = run_foxglove_bench(FoxgloveBenchOptions(rounds=1, cycles=200))
    assert "error" not in d
    assert d["cycles"] == 200 and d["dropped"] == 0
    assert d["loop_p50_us"] < 100.0  # a queue hand-over, not the encoding
    assert d["worker_us"]["median"] > 0
