"""The driver against the emulator over a real pty and over TCP, as a user runs them."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from p2dx_bridge.commands import Command
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.errors import ConnectError, TransportError
from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator
from tests.support.rawclient import OPEN_INT1, RawClient

QUIET = EmulatorSettings(world="open_room", angular_dynamics=False)


def _run_for(drv: Driver, seconds: float, vel: int | None = None, rvel: int = 0) -> int:
    n = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if vel is not None:
            drv.drive(vel, rvel)
        if drv.wait_sip() is not None:
            n += 1
    return n


def test_connect_status_fields_over_pty() -> None:
    with running_emulator(QUIET) as srv:
        with Driver(srv.pty_path, DriverSettings(enable_motors=False)) as drv:
            info = drv.connect()
            assert info.robot_class == "Pioneer"
            assert info.subclass.lower() == "p2dx"
            assert info.params.dist_conv == pytest.approx(0.84)
            assert info.config is not None and info.config.sip_cycle == 100
            n = _run_for(drv, 1.0)
            assert 8 <= n <= 12
            st = drv.state
            assert st is not None
            assert st.battery_v == pytest.approx(13.0)
            assert not st.motors_enabled
            assert abs(st.x_mm) < 1 and abs(st.y_mm) < 1
            assert any(math.isfinite(r) or math.isinf(r) for r in st.ranges_mm)


def test_drive_200_for_2s_matches_acceleration_limits() -> None:
    with running_emulator(QUIET) as srv:
        with Driver(srv.pty_path) as drv:
            info = drv.connect()
            accel = info.config.trans_accel if info.config else 300
            t0 = time.monotonic()
            _run_for(drv, 2.0, vel=200)
            elapsed = time.monotonic() - t0
            drv.drive(0, 0)
            st = drv.state
            assert st is not None
            # distance = v t - v^2 / (2 a) after the ramp, from the moment VEL arrived
            expected = 200 * elapsed - 200**2 / (2 * accel)
            # 60 mm is 0.3 s at 200 mm/s: room for the real-time emulator running that much
            # behind the host's wall clock on a loaded 2-core machine, on top of SIP timing
            assert st.x_mm == pytest.approx(expected, abs=120)
            assert abs(st.y_mm) < 5
            assert st.v_mm_s == pytest.approx(200, abs=5)


def test_connect_over_tcp_like_mobilesim() -> None:
    with running_emulator(QUIET, ServeOptions(pty=False, tcp=("127.0.0.1", 0))) as srv:
        with Driver(f"socket://127.0.0.1:{srv.tcp_port}") as drv:
            drv.connect()
            assert _run_for(drv, 0.5) >= 3
        # a second client after the first closed
        with Driver(f"socket://127.0.0.1:{srv.tcp_port}") as drv2:
            info = drv2.connect()
            assert info.subclass.lower() == "p2dx"
            assert _run_for(drv2, 0.5) >= 3


def test_close_and_reconnect_over_pty() -> None:
    with running_emulator(QUIET) as srv:
        for _ in range(2):
            with Driver(srv.pty_path) as drv:
                drv.connect()
                assert _run_for(drv, 0.4) >= 2
            wait = time.monotonic() + 1.0
            while srv.emu.device.is_open and time.monotonic() < wait:
                time.sleep(0.01)
            assert not srv.emu.device.is_open  # CLOSE reached the device
        assert srv.emu.device.counters.sessions == 2


def test_robot_left_open_by_a_dead_client_is_recovered() -> None:
    with running_emulator(QUIET) as srv:
        raw = RawClient(srv.pty_path)
        raw.handshake()
        raw.write(OPEN_INT1)
        assert raw.expect(1.0, lambda f: f.packet_id in (0x32, 0x33)) is not None
        raw.close()  # gone without CLOSE: the device keeps streaming SIPs
        with Driver(srv.pty_path) as drv:
            info = drv.connect()  # sees SIPs in reply to SYNC0, sends CLOSE, restarts
            assert info.subclass.lower() == "p2dx"
            assert _run_for(drv, 0.3) >= 2
        assert srv.emu.device.counters.sessions == 2


def test_watchdog_stop_and_resume_through_driver() -> None:
    with running_emulator(QUIET) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _run_for(drv, 1.5, vel=200)
            assert drv.state is not None and drv.state.v_mm_s > 150
            time.sleep(2.6)  # the client goes silent: no PULSE, no command
            assert srv.emu.device.watchdog_tripped
            assert srv.emu.robot.wheel_speeds[0] == pytest.approx(0, abs=1)
            drv.send(Command.PULSE)
            _run_for(drv, 1.5)
            assert drv.state.v_mm_s > 150  # back toward the last setpoint


def test_driver_keeps_link_alive_while_idle() -> None:
    with running_emulator(QUIET) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _run_for(drv, 3.0)
            assert not srv.emu.device.watchdog_tripped
            assert drv.counters.pulses >= 4


def test_nonexistent_port_is_a_clear_error() -> None:
    with pytest.raises(TransportError, match="/dev/ttyNOPE9"):
        Driver("/dev/ttyNOPE9").connect()
    proc = subprocess.run([sys.executable, "-m", "fusion_runtime.cli", "status", "--port", "/dev/ttyNOPE9"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert "/dev/ttyNOPE9" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_port_that_is_not_a_pioneer() -> None:
    import os

    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        settings = DriverSettings(sync_timeout_s=0.1, sync_retries=2)
        with pytest.raises(ConnectError, match="no Pioneer responding"):
            Driver(path, settings).connect()
    finally:
        os.close(master)
        os.close(slave)


def test_a_command_sent_in_copies_is_the_same_packets_again_in_one_write() -> None:
    # VEL 200 and RVEL -15 as ARCOS.md spells them (checksum: high byte, then low)
    import os

    vel_200 = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3B")
    rvel_m15 = bytes.fromhex("FA FB 06 15 1B 0F 00 24 1B")
    master, slave = os.openpty()
    try:
        drv = Driver(os.ttyname(slave), DriverSettings())
        drv.open()
        try:
            drv.drive(200, -15)
            drv.drive(200, -15, copies=2)
            want = vel_200 + rvel_m15 + (vel_200 + rvel_m15) * 2
            got = b""
            deadline = time.monotonic() + 2.0
            while len(got) < len(want) and time.monotonic() < deadline:
                got += os.read(master, 256)
            assert got == want
        finally:
            drv.close()
    finally:
        os.close(master)
        os.close(slave)
