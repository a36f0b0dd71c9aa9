"""`p2dx bench --quick --json` finishes and emits every figure (no thresholds)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

FIGURES = {
    "fuzzy": ("ours_us", "simpful_us", "skfuzzy_us", "ratio_simpful", "ratio_skfuzzy",
              "equivalent"),
    "cycle": ("p50_us", "p99_us"),
    "codec": ("sips_per_s", "commands_per_s"),
    "latency": ("p50_ms", "p99_ms", "context"),
    "mission": ("speedup", "loop_speedup", "two_process_speedup", "robot_s"),
    "emulator": ("cost_ms_per_sim_s", "speedup_alone"),
    "fleet": ("largest_passing_n", "stages"),
    "memory": ("run_peak_mb", "sim_peak_mb"),
}


def test_quick_json_has_every_figure() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli.main", "bench", "--quick", "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["quick"] is True
    for name, keys in FIGURES.items():
        assert name in data, name
        assert "error" not in data[name], data[name].get("error")
        for key in keys:
            assert key in data[name], f"{name}.{key}"
    assert data["fuzzy"]["equivalent"] is True
    assert [s["n"] for s in data["fleet"]["stages"]] == [2]


def test_unknown_only_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fusion_runtime.cli.main", "bench", "--only", "nope"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "--only: unknown benchmark nope" in proc.stderr
