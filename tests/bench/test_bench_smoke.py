"""`p2dx bench --quick --json` finishes and emits every figure as a real number (no thresholds:
figures live in the benchmark, not in tests)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FIGURES = {
    "fuzzy": ("ours_us", "simpful_us", "skfuzzy_us", "ratio_simpful", "ratio_skfuzzy",
              "equivalent"),
    "cycle": ("p50_us", "p99_us", "paced_p50_us", "paced_p99_us"),
    "codec": ("sips_per_s", "commands_per_s"),
    "latency": ("p50_ms", "p99_ms", "context"),
    "loop": ("p50_ms", "p99_ms", "compute_p50_us", "compute_p99_us", "floor"),
    "mission": ("speedup", "loop_speedup", "two_process_speedup", "robot_s"),
    "emulator": ("cost_ms_per_sim_s", "step_by_step_ms_per_sim_s", "ratio_steps_blocks",
                 "reference_ms_per_sim_s", "ratio_before_after", "speedup_alone"),
    "fleet": ("largest_passing_n", "stages"),
    "memory": ("run_peak_mb", "sim_peak_mb"),
    "route": ("segments", "grid_cells", "build_s", "plan_s"),
}


def _numbers(value: object) -> list[float]:
    """Every number inside a figure (summaries are dicts of median/p5/p95, stages lists)."""
    if isinstance(value, bool):
        return []
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return []


# Every benchmark once: about a minute on a quiet 2-core machine, over 4 minutes with two busy
# processes beside the test run. The bound only catches a hang; the figures are not judged.
@pytest.mark.timeout(960)
def test_quick_json_has_every_figure() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli", "bench", "--quick", "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["quick"] is True
    for name, keys in FIGURES.items():
        assert name in data, name
        assert "error" not in data[name], data[name].get("error")
        for key in keys:
            assert key in data[name], f"{name}.{key}"
            if key != "context":
                numbers = _numbers(data[name][key])
                assert numbers or isinstance(data[name][key], bool), f"{name}.{key} has no number"
                assert all(math.isfinite(x) and x >= 0 for x in numbers), f"{name}.{key}: {numbers}"
    assert data["fuzzy"]["equivalent"] is True
    assert [s["n"] for s in data["fleet"]["stages"]] == [2]


def test_unknown_only_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli", "bench", "--only", "nope"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "--only: unknown benchmark nope" in proc.stderr
