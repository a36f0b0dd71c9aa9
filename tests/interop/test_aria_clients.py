"""ARIA's own programs against our emulator: the examples over TCP (like MobileSim) and over a
pty (the serial path), sipDump against ``p2dx status``, and ARIA reading SIPs from a pty paced
at 9600 baud."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator
from tests.support.interop import aria_dir, aria_env, free_port, stop, tool


def _run(argv: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    """Run an ARIA program; stdout carries its log too (ARIA logs to stderr off a tty)."""
    return subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env=aria_env(), timeout=timeout_s)


def _example(name: str) -> str:
    return str(aria_dir() / "examples" / name)


def test_simple_connect_over_tcp() -> None:
    port = free_port()
    opts = ServeOptions(pty=False, tcp=("127.0.0.1", port))
    with running_emulator(EmulatorSettings(world="office"), opts) as srv:
        run = _run([_example("simpleConnect"), "-rh", "127.0.0.1", "-rrtp", str(port)], 60)
        assert srv.emu.device.counters.sessions == 1
    assert run.returncode == 0, run.stdout[-2000:]
    assert "simpleConnect: Connected to robot." in run.stdout
    assert "Subtype: p2dx" in run.stdout and "Battery=13.00V" in run.stdout


def test_simple_connect_over_a_pty() -> None:
    with running_emulator(EmulatorSettings(world="office")) as srv:
        # -rrtp 1: a closed TCP port, so ArRobotConnector falls through to the serial port.
        run = _run([_example("simpleConnect"), "-rp", str(srv.pty_path), "-rrtp", "1"], 60)
    assert run.returncode == 0, run.stdout[-2000:]
    assert "simpleConnect: Connected to robot." in run.stdout


def test_simple_motion_commands_over_tcp() -> None:
    port = free_port()
    opts = ServeOptions(pty=False, tcp=("127.0.0.1", port))
    with running_emulator(EmulatorSettings(world="office", model="p3dx"), opts) as srv:
        run = _run([_example("simpleMotionCommands"), "-rh", "127.0.0.1", "-rrtp", str(port)],
                   90)
        x, y, _ = srv.emu.robot.true_pose
        assert srv.emu.robot.collisions == 0
    assert "simpleMotionCommands: Connected." in run.stdout
    assert abs(x) + abs(y) > 1000.0  # the script drives about 1.8 m


@pytest.mark.parametrize("example", ["gotoActionExample", "wanderAndLogData"])
def test_action_examples_drive_our_robot(example: str, tmp_path: Path) -> None:
    port = free_port()
    opts = ServeOptions(pty=False, tcp=("127.0.0.1", port))
    with running_emulator(EmulatorSettings(world="open_room"), opts) as srv:
        proc = subprocess.Popen([_example(example), "-rh", "127.0.0.1", "-rrtp", str(port)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=aria_env(), cwd=tmp_path)
        try:
            time.sleep(12.0)
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            x, y, _ = srv.emu.robot.true_pose
        finally:
            stop(proc)
        assert srv.emu.device.counters.sessions == 1
        assert srv.emu.device.counters.commands > 50
    assert abs(x) + abs(y) > 300.0, (x, y)


def _sipdump_rows(out: str) -> list[list[float]]:
    return [[float(int(v.split("=")[-1], 16)) if v.startswith("stall=") else float(v)
             for v in line.split()[3:]]
            for line in out.splitlines() if line.startswith("SIP ")]


def test_sipdump_agrees_with_p2dx_status() -> None:
    """The same robot at rest, read by ARIA (sipDump) and by us (p2dx status --json)."""
    port = free_port()
    opts = ServeOptions(pty=False, tcp=("127.0.0.1", port))
    settings = EmulatorSettings(world="office", pose=(500.0, 200.0, 20.0))
    with running_emulator(settings, opts):
        dump = _run([str(tool("sipDump")), "--seconds", "3", "-rh", "127.0.0.1", "-rrtp",
                     str(port)], 60)
        status = subprocess.run([sys.executable, "-m", "fusion_runtime.cli", "status", "--port",
                                 f"socket://127.0.0.1:{port}", "--seconds", "3", "--json"],
                                capture_output=True, text=True, timeout=60)
    rows = _sipdump_rows(dump.stdout)
    assert len(rows) >= 20, dump.stdout[-2000:]
    lines = [json.loads(x) for x in status.stdout.splitlines() if x.startswith("{")]
    sips = [d for d in lines if "x_mm" in d]
    assert len(sips) >= 20, status.stdout[-2000:] + status.stderr[-2000:]
    aria, ours = rows[-1], sips[-1]
    # columns: x y th vel rotvel batt stall lstall rstall sonar0..15
    assert aria[0] == pytest.approx(ours["x_mm"], abs=1.0)
    assert aria[1] == pytest.approx(ours["y_mm"], abs=1.0)
    assert aria[2] == pytest.approx(ours["th_deg"], abs=0.1)
    assert aria[5] == pytest.approx(ours["battery_v"], abs=0.1)
    assert aria[6] == 0 and not any(ours["stall"])
    for disc, (a, b) in enumerate(zip(aria[9:25], ours["sonar_mm"], strict=True)):
        assert a == pytest.approx(5000 if b is None else b, abs=2.0), disc


def test_sipdump_serial_at_9600_baud_keeps_10_hz() -> None:
    with running_emulator(EmulatorSettings(world="office"), ServeOptions(baud=9600)) as srv:
        dump = _run([str(tool("sipDump")), "--seconds", "5", "--serial-only", "-rp",
                     str(srv.pty_path), "-rb", "9600"], 60)
    rows = _sipdump_rows(dump.stdout)
    t_ms = [float(line.split()[2]) for line in dump.stdout.splitlines() if line.startswith("SIP ")]
    assert len(rows) >= 40, dump.stdout[-2000:]
    rate = (len(t_ms) - 1) / ((t_ms[-1] - t_ms[0]) / 1000.0)
    print(f"\nsipDump over a 9600 baud pty: {len(t_ms)} SIPs, {rate:.2f} SIPs/s")
    assert rate == pytest.approx(10.0, abs=0.3)
