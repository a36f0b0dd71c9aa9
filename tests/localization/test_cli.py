"""`p2dx run --map` localizes by default, as a user runs it: `p2dx sim` with a biased odometry
on a pty in lockstep, the run against it, and the emulator's truth file as the judge."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fusion_runtime.cli.main import main

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]
GOAL = (12000.0, 5000.0)


def _sim(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[str], Path, Path]:
    link = tmp_path / "robot"
    truth = tmp_path / "truth.jsonl"
    proc = subprocess.Popen(
        P2DX + ["sim", "--world", "office", "--model", "p3dx", "--lockstep", "--link", str(link),
                "--seed", "3", "--sonar-noise", "20", "--odometry-error", "0.01",
                "--odometry-bias", "1.01,0.99,1.02", "--truth", str(truth), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while not link.exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the emulator did not start"
        time.sleep(0.05)
    return proc, link, truth


def _run(link: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(P2DX + ["run", "--port", str(link), "--map", "office", "--goal", "12,5",
                                  "--start", "0,0,0", "--no-telemetry", "--quiet",
                                  "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=240)


def _last_truth(path: Path) -> dict[str, float]:
    rows = path.read_text().splitlines()
    return json.loads(rows[-1])  # type: ignore[no-any-return]


@pytest.mark.parametrize("mode", ["default", "off"])
def test_a_map_run_localizes_unless_told_not_to(tmp_path: Path, mode: str) -> None:
    sim, link, truth = _sim(tmp_path)
    try:
        run = _run(link, tmp_path / "run", *(["--localization", "off"] if mode == "off" else []))
    finally:
        sim.terminate()
        sim.wait(timeout=20)
    end = _last_truth(truth)
    true_error = math.hypot(end["x_mm"] - GOAL[0], end["y_mm"] - GOAL[1])
    states = [json.loads(line) for line in (tmp_path / "run" / "states.jsonl").read_text()
              .splitlines()]
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    if mode == "default":
        assert run.returncode == 0, run.stderr
        assert "localization: sonar MCL on the map, from start" in run.stderr
        assert {s["pose_source"] for s in states} == {"mcl"}
        assert len(states[-1]["pose_cov"]) == 4
        assert true_error <= 300.0  # by the emulator's truth
        assert metrics["localization"]["updates"] > 10
        # the dead-reckoned pose beside it, for the report's path
        assert math.isfinite(states[-1]["odom_x_mm"])
    else:
        # the same bias, dead reckoning: it believes what the emulator's truth denies
        assert {s["pose_source"] for s in states} == {"odometry"}
        assert "localization" not in metrics
        assert true_error > 1000.0 or run.returncode != 0


@pytest.mark.parametrize("extra, message", [
    (["--goal", "1,0", "--localization", "mcl"], "--localization mcl needs --map"),
    (["--goal", "1,0", "--global-localization"], "--global-localization needs --map"),
    (["--map", "office", "--goal", "12,5", "--start", "0,0,0", "--localization", "off",
      "--global-localization"], "--global-localization needs localization on"),
])
def test_localization_options_that_cannot_work_exit_2_before_anything_moves(
        extra: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--port", "/dev/ttyNOPE0", "--no-telemetry", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and "ttyNOPE0" not in err
