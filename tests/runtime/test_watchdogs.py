"""The mission watchdogs end to end: each new outcome (motors_disabled, stalled, no_progress,
timeout), --on-motors-off wait and --on-stall backoff, the route-derived timeout, exit codes and
complete run folders. The runtime drives the emulator through the driver over a real pty in
lockstep, so the times below are simulated seconds."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from fusion_runtime.config import Config, with_overrides
from fusion_runtime.mission import MissionOptions, MissionOutcome, run_mission
from fusion_runtime.safety import OUTCOMES, Safety, exit_code, mission_timeout_s
from sim_device.emulator import EmulatorSettings
from sim_device.faults import FaultSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]
RUN_FILES = ("run.json", "cycles.jsonl", "states.jsonl", "commands.jsonl", "health.jsonl",
             "metrics.json")


def _cfg(**loop: Any) -> Config:
    return with_overrides(Config(), telemetry={"enabled": False}, loop=loop)


def _mission(tmp_path: Path, faults: FaultSettings, goal_mm: tuple[float, float] = (4000.0, 0.0),
             **loop: Any) -> MissionOutcome:
    """open_room, start (0, 0), in lockstep; the run folder goes to tmp_path."""
    settings = EmulatorSettings(world="open_room", faults=faults, seed=5)
    with running_emulator(settings, ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        return run_mission(MissionOptions(port=srv.pty_path, goal_mm=goal_mm, cfg=_cfg(**loop),
                                          out_dir=tmp_path))


def _metrics(tmp_path: Path) -> dict[str, Any]:
    for name in RUN_FILES:
        assert (tmp_path / name).is_file(), name
    return dict(json.loads((tmp_path / "metrics.json").read_text()))


def _finish(tmp_path: Path, out: MissionOutcome) -> dict[str, Any]:
    """What p2dx run does after the mission: metrics.json into the run folder."""
    (tmp_path / "metrics.json").write_text(json.dumps(out.metrics, default=str))
    return _metrics(tmp_path)


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_motors_off_for_good_ends_motors_disabled_after_bounded_enables(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(motors_off_at_s=2.0))
    res = out.result
    assert res.outcome == "motors_disabled" and exit_code(res.outcome) == 1
    for word in ("MOTORS button", "e-stop", "battery"):
        assert word in res.message
    assert "\n" not in res.message
    assert res.safety["enables_sent"] == 3
    assert 2.0 < res.elapsed_s < 2.0 + 3 * 0.5 + 1.0  # three ENABLEs 0.5 s apart, then out
    m = _finish(tmp_path, out)
    assert m["outcome"] == "motors_disabled" and m["exit_code"] == 1
    health = _jsonl(tmp_path / "health.jsonl")
    assert health[-1]["motors"] == "off" and health[-1]["motors_wait_s"] > 1.0


def test_motors_wait_holds_with_zero_commands_then_reaches_the_goal(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(motors_off_at_s=2.0, motors_on_at_s=8.0),
                   on_motors_off="wait")
    res = out.result
    assert res.outcome == "goal", res.message
    assert 5.0 < float(res.safety["motors_wait_s"]) < 7.0  # off at 2 s, back at 8 s
    assert res.safety["enables_sent"] == 3
    m = _finish(tmp_path, out)
    assert m["safety"]["motors_wait_s"] == res.safety["motors_wait_s"]
    health = _jsonl(tmp_path / "health.jsonl")
    assert "waiting" in {h["motors"] for h in health}
    cmds = _jsonl(tmp_path / "commands.jsonl")
    waiting = [c for c in cmds if 4.5 < c["t"] < 7.5]
    assert waiting and all(c["vel_mm_s"] == 0 and c["rvel_deg_s"] == 0 for c in waiting)


def test_stalled_wheels_end_the_mission_with_stop(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(jam_at_s=2.0))
    res = out.result
    assert res.outcome == "stalled" and exit_code("stalled") == 1
    assert "--on-stall backoff" in res.message
    # stall_time_s 1 s after the jam at 2 s after OPEN; mission time starts when connect ends,
    # a few SIP cycles (< 0.6 s of the emulator's clock) after OPEN
    assert 2.0 - 0.6 + 1.0 < res.elapsed_s < 4.5
    assert _finish(tmp_path, out)["safety"]["stalls"] == 1


def test_backoff_reverses_a_bounded_distance_then_the_fusion_goes_on(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(jam_at_s=2.0, jam_for_s=3.0), on_stall="backoff")
    res = out.result
    assert res.outcome == "goal", res.message
    assert 1 <= int(res.safety["backoffs"]) <= 3
    cmds = _jsonl(tmp_path / "commands.jsonl")
    reverse = [c for c in cmds if c["vel_mm_s"] < 0]
    assert reverse and all(c["vel_mm_s"] == -150 for c in reverse)
    # each backoff lasts at most 2 x 300 mm / 150 mm/s + 1 s
    assert len(reverse) <= int(res.safety["backoffs"]) * 51


def test_backoffs_are_bounded_then_stalled(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(jam_at_s=2.0), on_stall="backoff", backoff_max=2)
    res = out.result
    assert res.outcome == "stalled" and "after 2 backoffs" in res.message
    assert res.safety["backoffs"] == 2 and res.safety["stalls"] == 3


def test_goal_behind_a_wall_ends_no_progress(tmp_path: Path) -> None:
    # the watchdog alone: no routes on the sonar grid (tests/mapping has those)
    out = _mission(tmp_path, FaultSettings(), goal_mm=(15000.0, 0.0), progress_window_s=8.0,
                   on_stall="backoff", replans=0)
    res = out.result
    assert res.outcome == "no_progress", (res.outcome, res.message)
    assert "did not fall by 0.5 m in 8 s" in res.message
    assert res.final_error_mm > 5000
    # one recovery turn (the default loop.progress_recoveries), then a second whole window
    assert res.safety["recoveries"] == 1
    assert res.elapsed_s >= 16.0
    health = [json.loads(line) for line in (tmp_path / "health.jsonl").read_text().splitlines()]
    assert health[0]["recoveries"] == 0 and health[-1]["recoveries"] == 1



def test_timeout_option_bounds_the_mission(tmp_path: Path) -> None:
    out = _mission(tmp_path, FaultSettings(), max_duration_s=3.0)
    assert out.result.outcome == "timeout" and "3 s" in out.result.message
    assert 3.0 <= out.result.elapsed_s < 3.5


def test_default_timeout_is_derived_from_the_route() -> None:
    cfg = Config()
    assert mission_timeout_s(cfg, (0.0, 0.0), (12000.0, 5000.0)) == pytest.approx(4 * 13000 / 300)
    assert mission_timeout_s(cfg, (0.0, 0.0), (1000.0, 0.0)) == 120.0
    fixed = with_overrides(cfg, loop={"max_duration_s": 30.0})
    assert mission_timeout_s(fixed, (0.0, 0.0), (12000.0, 5000.0)) == 30.0


def test_safety_progress_window_pauses_while_the_motors_are_off() -> None:
    cfg = _cfg(progress_window_s=5.0, motors_enable_retries=0, on_motors_off="wait",
               progress_recoveries=0)
    s = Safety(cfg, timeout_s=1000.0, enable=None)
    t = 0.0
    for _ in range(200):  # 20 s with the motors off: waiting, never no_progress
        t += 0.1
        assert s.check(t, 0, 0, 5000.0, False, False, 0.0).action == "hold"
    for _ in range(40):  # motors back but no progress for 4 s: still within the window
        t += 0.1
        assert s.check(t, 0, 0, 5000.0, True, False, 200.0).action == "drive"
    for _ in range(20):
        t += 0.1
        v = s.check(t, 0, 0, 5000.0, True, False, 200.0)
    assert v.outcome == "no_progress"
    assert s.report.motors_wait_s == pytest.approx(19.9, abs=0.2)


def test_every_outcome_has_a_documented_exit_code() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "reliability.md").read_text()
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for outcome, (code, _) in OUTCOMES.items():
        assert f"`{outcome}`" in doc and f"`{outcome}`" in readme, outcome
        assert code in (0, 1, 130)


def test_cli_run_motors_off_is_one_line_exit_1_and_a_complete_run_folder(tmp_path: Path) -> None:
    faults = FaultSettings(motors_off_at_s=1.5)
    with running_emulator(EmulatorSettings(world="open_room", faults=faults),
                          ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        proc = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--goal", "4,0",
                                      "--no-telemetry", "--quiet", "--out", str(tmp_path),
                                      "--on-motors-off", "stop"],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("p2dx run: motors_disabled: ")
    assert "MOTORS button" in lines[0]
    m = _metrics(tmp_path)
    assert m["outcome"] == "motors_disabled" and m["exit_code"] == 1


def test_cli_connect_failure_leaves_a_complete_run_folder(tmp_path: Path) -> None:
    conf = tmp_path / "fast.toml"
    conf.write_text("[link]\nsync_timeout_s = 0.1\nsync_retries = 2\n")
    master, slave = os.openpty()
    try:
        proc = subprocess.run(P2DX + ["run", "--port", os.ttyname(slave), "--goal", "1,0",
                                      "--no-telemetry", "--config", str(conf),
                                      "--out", str(tmp_path / "run")],
                              capture_output=True, text=True, timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 1 and "no Pioneer responding" in proc.stderr
    assert "Traceback" not in proc.stderr
    m = _metrics(tmp_path / "run")
    assert m["outcome"] == "connect_failed" and m["exit_code"] == 1


@pytest.mark.parametrize("argv", [["--timeout", "-1"], ["--connect-timeout", "0"],
                                  ["--on-stall", "dance"]])
def test_cli_watchdog_option_mistakes_exit_2(argv: list[str]) -> None:
    proc = subprocess.run(P2DX + ["run", "--port", "/dev/ttyNOPE0", "--goal", "1,0",
                                  "--no-telemetry", *argv], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert argv[0] in proc.stderr


def test_mission_time_is_finite(tmp_path: Path) -> None:
    # a sanity bound on the whole file: every mission above ends (no watchdog left unarmed)
    assert math.isfinite(mission_timeout_s(Config(), (0.0, 0.0), (1e6, 1e6)))
