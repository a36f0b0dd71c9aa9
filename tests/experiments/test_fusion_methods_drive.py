"""Every fusion method drives the robot through the real emulator, and the scenario suite
(`python -m p2dx_benchmarks.suite`) runs end to end and writes its JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from fusion_runtime.config import Config
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from p2dx_benchmarks.suite import METHODS

ROOT = Path(__file__).resolve().parents[2]


def _cfg(method: str) -> Config:
    base = Config()
    return base.model_copy(update={
        "telemetry": base.telemetry.model_copy(update={"enabled": False}),
        "fusion": base.fusion.model_copy(update={"method": method}),
    })


@pytest.mark.parametrize("method", METHODS)
def test_method_reaches_goal_in_open_room(method: str, tmp_path: Path) -> None:
    res = run_office_mission(DemoOptions(world="open_room", goal=(3000.0, 0.0), cfg=_cfg(method),
                                         out_dir=tmp_path, quiet=True, seed=0))
    m = res.metrics
    assert m["outcome"] == "goal", m
    assert m["goal_reached"] is True
    assert m["collisions"] == 0
    assert m["final_error_m"] <= 0.1 + 1e-9


@pytest.mark.timeout(450)  # four lockstep missions; slow only on a loaded machine
def test_suite_cli_writes_both_methods(tmp_path: Path) -> None:
    out = tmp_path / "suite.json"
    md = tmp_path / "suite.md"
    proc = subprocess.run(
        [sys.executable, "-m", "p2dx_benchmarks.suite", "--offices", "1", "--methods", "dif,mean",
         "--jobs", "1", "--out", str(out), "--markdown", str(md)],
        cwd=ROOT, capture_output=True, text=True, timeout=400,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text(encoding="utf-8"))
    assert list(data["summary"]) == ["dif", "mean"]
    assert sorted((r["scenario"], r["method"]) for r in data["runs"]) == [
        ("office", "dif"), ("office", "mean"),
        ("random_office_0", "dif"), ("random_office_0", "mean")]
    assert not [r for r in data["runs"] if "error" in r]
    for s in data["summary"].values():
        assert s["runs"] == 2
        assert set(s["indexes"]) == {"safety_mm", "average_velocity_mm_s", "smoothness_deg",
                                     "travelled_distance_m", "elapsed_time_s"}
    assert md.read_text(encoding="utf-8").startswith("| method |")
    assert "1/2 k" not in proc.stdout  # the progress bar goes to stderr, not into the table
    assert "4/4" in proc.stderr


def test_unknown_method_is_rejected() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "p2dx_benchmarks.suite", "--methods", "dif,nope", "--out", "/dev/null"],
        cwd=ROOT, capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 2  # argparse's usage error, before any mission runs
    assert proc.stdout == ""
    assert proc.stderr.startswith("usage: python -m p2dx_benchmarks.suite ")
    assert proc.stderr.splitlines()[-1] == (
        "python -m p2dx_benchmarks.suite: error: --methods: unknown method nope; "
        f"known: {', '.join(METHODS)}")
