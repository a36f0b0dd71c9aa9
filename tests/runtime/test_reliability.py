"""Reliability and safety: link faults, reconnection, watchdog on a killed runtime,
bad configuration and command lines, shutdown by signal — each over real ptys."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fusion_runtime.config import Config
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from p2dx_bridge.errors import TransportError
from p2dx_bridge.transport import open_link
from sim_device.emulator import EmulatorSettings
from sim_device.faults import FaultSettings
from tests.support.emulated import running_emulator, wait_until

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def _quiet_cfg(**loop: object) -> Config:
    base = Config()
    cfg = base.model_copy(update={"telemetry": base.telemetry.model_copy(update={"enabled": False})})
    if loop:
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update=loop)})
    return cfg


def _mission(tmp_path: Path, faults: FaultSettings, realtime: bool = False, **loop: object):  # type: ignore[no-untyped-def]
    opts = DemoOptions(world="open_room", goal=(4000.0, 0.0), cfg=_quiet_cfg(**loop), out_dir=tmp_path,
                       realtime=realtime, quiet=True, faults=faults, seed=3)
    return run_office_mission(opts)


def test_corrupted_bytes_and_dropped_sips_mission_completes(tmp_path: Path) -> None:
    res = _mission(tmp_path, FaultSettings(corrupt_rate=0.01, drop_rate=0.05))
    assert res.metrics["goal_reached"] and res.metrics["collisions"] == 0
    emu, mis = res.emulator, res.mission
    fc = emu.faults.counters
    # both faults fired: one SIP in 20 is to be dropped and about two in five garbled, of the
    # mission's 150-200; how many varies over a pty (the loop's hold is on the wall clock, and
    # the injector draws for every byte written, so other commands mean other draws)
    assert fc.dropped_sips >= 1 and fc.corrupted_sips >= 5
    # every SIP the emulator built is either decoded, dropped, or lost to a corrupted frame
    lost = emu.device.counters.sips - mis.sips
    assert abs(lost - (fc.dropped_sips + fc.corrupted_sips)) <= 3
    # a corrupted SIP shows as a checksum error, a bad count, or a resync on a damaged header
    assert mis.bad_checksum + mis.bad_count + mis.resyncs >= fc.corrupted_sips - 3
    health = [json.loads(line) for line in (tmp_path / "health.jsonl").read_text().splitlines()]
    assert health[-1]["checksum_errors"] > 0


def test_sip_stream_stall_holds_then_resumes(tmp_path: Path) -> None:
    res = _mission(tmp_path, FaultSettings(stall_ms=300, stall_every_s=4.0), realtime=True)
    assert res.metrics["goal_reached"]
    assert res.mission.result.stale_cycles >= 1  # it noticed and held
    cmds = [json.loads(line) for line in (tmp_path / "commands.jsonl").read_text().splitlines()]
    assert cmds, "no commands recorded"


def test_link_close_is_detected_and_mission_resumes(tmp_path: Path) -> None:
    res = _mission(tmp_path, FaultSettings(close_after_s=3.0, reopen_after_s=1.0), realtime=True,
                   on_link_loss="resume", reconnect_backoff_min_s=0.2)
    assert res.mission.result.reconnects >= 1
    assert res.metrics["goal_reached"] and res.metrics["collisions"] == 0
    assert res.emulator.device.counters.sessions >= 2


def test_link_close_with_stop_policy_ends_the_mission(tmp_path: Path) -> None:
    t0 = time.monotonic()
    res = _mission(tmp_path, FaultSettings(close_after_s=2.0), realtime=True, on_link_loss="stop")
    assert res.mission.result.outcome == "link_lost"
    assert res.exit_code == 1
    # Ended by the loss, not by the mission's 120 s limit: the outcome says so. The wall bound
    # only catches a hang; connect and teardown take several seconds on a loaded machine.
    assert time.monotonic() - t0 < 60.0
    assert res.mission.result.elapsed_s < 2.0 + 3.0  # robot time: closed at 2 s, then no SIP


def test_reset_notice_reconnects(tmp_path: Path) -> None:
    res = _mission(tmp_path, FaultSettings(reset_after_s=2.0), realtime=True, on_link_loss="resume",
                   reconnect_backoff_min_s=0.2)
    assert res.emulator.faults.counters.resets == 1
    assert res.mission.result.reconnects == 1
    assert res.metrics["goal_reached"]


# The waits below only bound a hang: each returns as soon as its condition holds. Starting a
# `p2dx` process and connecting took over 10 s with two busy processes beside the tests.
def test_killed_runtime_is_stopped_by_the_robot_watchdog() -> None:
    with running_emulator(EmulatorSettings(world="open_room")) as srv:
        proc = subprocess.Popen(P2DX + ["drive", "--port", srv.pty_path, "--vel", "200", "--seconds", "30"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert wait_until(lambda: srv.emu.robot.wheel_speeds[0] > 150, 60.0), "never drove"
            proc.kill()  # SIGKILL: no CLOSE, no VEL 0
            t_kill = time.monotonic()
            assert wait_until(lambda: srv.emu.device.watchdog_tripped, 15.0)
            t_trip = time.monotonic() - t_kill
            # On the robot's clock the trip comes 2 s after the last packet, one physics step
            # late at most. The wall-clock bound is loose on purpose: on a loaded 2-core machine
            # the emulator thread may run late, which says nothing about the watchdog.
            after = srv.emu.device.watchdog_trip_after_s
            assert 2.0 < after <= 2.0 + 2 * srv.emu.settings.physics_dt_s + 1e-9
            assert t_trip <= 10.0
            assert wait_until(lambda: abs(srv.emu.robot.wheel_speeds[0]) < 1, 10.0)
        finally:
            proc.kill()
            proc.wait(5)


def test_sigterm_stops_robot_and_leaves_complete_files(tmp_path: Path) -> None:
    with running_emulator(EmulatorSettings(world="open_room")) as srv:
        out = tmp_path / "run"
        rec = tmp_path / "run.mcap"
        proc = subprocess.Popen(P2DX + ["run", "--port", srv.pty_path, "--goal", "50,0", "--no-telemetry",
                                        "--out", str(out), "--record", str(rec), "--quiet"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert wait_until(lambda: srv.emu.robot.wheel_speeds[0] > 100, 60.0), "never drove"
            time.sleep(1.0)
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=15)
        finally:
            proc.kill()
        assert proc.returncode == 130
        assert "Traceback" not in err
        assert wait_until(lambda: not srv.emu.device.is_open, 10.0)  # CLOSE arrived
        assert not srv.emu.robot.motors_enabled  # ENABLE 0 / CLOSE
    rows = [json.loads(line) for line in (out / "cycles.jsonl").read_text().splitlines()]
    assert len(rows) > 5
    from fusion_runtime.telemetry.recorder import read_recording

    assert sum(1 for _ in read_recording(rec)) > 10


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[controllers.goal]\nk_rho_mm = -5\n", "controllers.goal.k_rho_mm"),
        ("[fuzzy]\ncolour = 3\n", "fuzzy.colour: unknown key"),
        ("[fuzzy]\nbreakpoints_mm = [250.0, 900.0, 500.0, 1500.0, 2500.0]\n", "fuzzy.breakpoints_mm"),
        ("[fuzzy]\nsingletons = [0.01, -0.1, 1.0, 10.0, 100.0]\n", "fuzzy.singletons"),
        ("[loop]\ngoal_tolerance_mm = \"near\"\n", "loop.goal_tolerance_mm"),
        ("[link\nbaud = 9600\n", "invalid TOML"),
    ],
)
def test_bad_configuration_exits_2_naming_key_and_file(tmp_path: Path, text: str, needle: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with running_emulator(EmulatorSettings(world="open_room")) as srv:
        proc = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--goal", "1,0", "--config", str(bad),
                                      "--no-telemetry"], capture_output=True, text=True, timeout=30)
        assert srv.emu.device.counters.sessions == 0  # nothing connected, nothing moved
    assert proc.returncode == 2
    assert needle in proc.stderr and str(bad) in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["drive", "--port", "/dev/null-nope", "--vel", "fast"],
        ["run", "--port", "/dev/ttyNOPE0", "--goal", "1,0", "--no-telemetry"],
        ["run", "--port", "/dev/ttyNOPE0", "--goal", "1;0", "--no-telemetry"],
        ["run", "--port", "/dev/ttyNOPE0", "--goal", "nan,0", "--no-telemetry"],
        ["status"],
        ["demo", "--goal", "100,100", "--no-telemetry", "--quiet"],
        ["sim", "--tcp", "nohost"],
        ["sim", "--world", "atlantis"],
    ],
)
def test_cli_mistakes_are_one_clear_line(argv: list[str], tmp_path: Path) -> None:
    proc = subprocess.run(P2DX + argv + (["--out", str(tmp_path / "o")] if argv[0] == "demo" else []),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip()


def test_busy_port_is_reported() -> None:
    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        first = open_link(path)
        try:
            with pytest.raises(TransportError, match="busy"):
                open_link(path)
        finally:
            first.close()
    finally:
        os.close(master)
        os.close(slave)


def test_safe_defaults() -> None:
    tel = Config().telemetry
    assert all("127.0.0.1" in e for e in tel.listen)
    assert tel.multicast_scouting is False
    assert tel.accept_commands is False
    from fusion_runtime.telemetry.session import TelemetrySettings, build_zenoh_config

    conf = json.loads(build_zenoh_config(TelemetrySettings()).get_json("scouting/multicast/enabled"))
    assert conf is False
