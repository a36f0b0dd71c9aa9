"""Connecting under noise and lost commands: the driver against the emulator over a real pty in
lockstep, with chosen client packets lost on the way to the device (as a corrupted frame is)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest

from p2dx_benchmarks.faults import connect_once
from p2dx_bridge.commands import Command
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.errors import ConnectError
from p2dx_bridge.framing import Frame
from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions, Server
from tests.support.emulated import running_emulator

LOCKSTEP = ServeOptions(lockstep=True, lockstep_timeout_s=0.5)
SETTINGS = DriverSettings(trans_accel_mm_s2=500.0, trans_decel_mm_s2=400.0, rot_accel_deg_s2=80.0,
                          trans_vel_max_mm_s=600.0)


def _lose(srv: Server, match: Callable[[Frame], bool], times: int = 1) -> list[int]:
    """Make the device lose the first ``times`` client frames that ``match`` (all of them for
    ``times`` < 0), as if corrupted on the way. Returns the ids that were lost."""
    dev = srv.emu.device
    original = dev._on_frame
    lost: list[int] = []

    def on_frame(frame: Frame, now: float) -> None:
        if match(frame) and (times < 0 or len(lost) < times):
            lost.append(frame.packet_id)
            return
        original(frame, now)

    dev._on_frame = on_frame  # type: ignore[method-assign]
    return lost


def _cmd(*commands: int) -> Callable[[Frame], bool]:
    """Frames of these commands carrying an argument (so OPEN int 1, not the bare SYNC1)."""
    return lambda f: f.packet_id in commands and len(f.payload) > 0


@contextmanager
def _lockstep(settings: EmulatorSettings | None = None) -> Iterator[Server]:
    with running_emulator(settings or EmulatorSettings(world="open_room"), LOCKSTEP) as srv:
        yield srv


def test_lost_open_is_retried_and_proved_by_a_sip() -> None:
    with _lockstep() as srv:
        lost = _lose(srv, _cmd(Command.OPEN))
        with Driver(srv.pty_path, SETTINGS) as drv:
            info = drv.connect()
            assert drv.wait_sip(1.0) is not None
        assert lost == [Command.OPEN]
        assert info.motors_enabled and info.unverified == ()
        assert srv.emu.device.counters.sessions == 1


def test_lost_enable_and_sonar_are_resent_until_the_flags_show_them() -> None:
    with _lockstep() as srv:
        dev = srv.emu.device
        opened = dev._open

        def open_sonar_off(now: float) -> None:
            opened(now)
            dev.sonar.enabled = False  # a controller whose FLASH starts the sonar off

        dev._open = open_sonar_off  # type: ignore[method-assign]
        lost = _lose(srv, _cmd(Command.ENABLE, Command.SONAR), times=3)
        with Driver(srv.pty_path, SETTINGS) as drv:
            info = drv.connect()
            assert info.motors_enabled and info.sonar_enabled
            assert info.resent >= 3 and info.unverified == ()
            assert srv.emu.robot.motors_enabled and srv.emu.sonar.enabled
        assert sorted(lost) == [Command.ENABLE, Command.ENABLE, Command.SONAR] or sorted(lost) == [
            Command.ENABLE, Command.SONAR, Command.SONAR]


def test_lost_seta_setv_setra_are_resent_until_config_shows_them() -> None:
    with _lockstep() as srv:
        lost = _lose(srv, _cmd(Command.SETA, Command.SETRA, Command.SETV), times=3)
        with Driver(srv.pty_path, SETTINGS) as drv:
            info = drv.connect()
            r = srv.emu.robot
            assert (r.trans_accel_mm_s2, r.trans_decel_mm_s2) == (500.0, 400.0)
            assert r.rot_accel_deg_s2 == 80.0 and r.max_vel_mm_s == 600.0
            assert info.unverified == () and info.resent >= 3
        assert len(lost) == 3


def test_enable_refused_is_reported_not_fatal() -> None:
    with _lockstep() as srv:
        srv.emu.device.motors_locked_out = True  # e-stop pressed before the client came
        with Driver(srv.pty_path, DriverSettings(verify_retries=2)) as drv:
            info = drv.connect()
            assert not info.motors_enabled and info.unverified == ("ENABLE",)
        assert srv.emu.device.counters.enable_refused == 3  # first ENABLE + 2 re-sends


def test_lost_first_sip_and_lost_pulse_do_not_deadlock_lockstep() -> None:
    with _lockstep() as srv:
        emu = srv.emu
        original = emu.sip_bytes
        calls = {"n": 0}

        def sip_bytes() -> bytes | None:
            calls["n"] += 1
            sip = original()
            return None if calls["n"] == 1 else sip  # the first SIP of the session is lost

        emu.sip_bytes = sip_bytes  # type: ignore[method-assign]
        # the PULSEs that end the connect burst and the first checks are lost too
        dev = srv.emu.device
        _lose(srv, lambda f: f.packet_id == Command.PULSE and not f.payload and dev.is_open,
              times=3)
        t0 = time.monotonic()
        with Driver(srv.pty_path) as drv:
            drv.connect()
            got = sum(drv.wait_sip(1.0) is not None for _ in range(5))
        assert got == 5
        assert time.monotonic() - t0 < 6.0


def test_robot_that_never_opens_fails_within_connect_timeout() -> None:
    with _lockstep() as srv:
        _lose(srv, _cmd(Command.OPEN), times=-1)
        t0 = time.monotonic()
        with Driver(srv.pty_path, DriverSettings(connect_timeout_s=2.5)) as drv:
            with pytest.raises(ConnectError, match=r"no connection within 2.5 s after \d+ tries"):
                drv.connect()
        assert time.monotonic() - t0 < 2.5 + 1.5
        assert srv.emu.device.counters.sessions == 0


@pytest.mark.parametrize("seed", [3, 7, 11, 19])
def test_seeded_connect_under_corruption_drops_and_a_stale_session(seed: int) -> None:
    # 2 % of bytes flipped both ways, 10 % of SIPs dropped, a session a dead client left open
    res = connect_once(seed, corrupt=0.02, drop=0.10, stale=True)
    assert res.ok, res.error


def test_a_failed_write_in_the_cycle_is_raised_by_the_next_wait_sip() -> None:
    from p2dx_bridge.errors import TransportError

    with _lockstep() as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            assert drv.wait_sip(1.0) is not None
            link = drv.link
            assert link is not None

            def broken(data: bytes) -> None:
                raise TransportError("pty: write failed: [Errno 5] Input/output error")

            link.write = broken  # type: ignore[method-assign]
            drv.drive(100, 0)  # the port died between the SIP and the command: no raise here
            assert not drv.connected
            with pytest.raises(TransportError, match="write failed"):
                drv.wait_sip(1.0)


def test_a_controller_left_open_is_found_open_and_a_closed_one_is_not() -> None:
    from p2dx_benchmarks.faults import _leave_session_open

    with running_emulator(EmulatorSettings(world="open_room"), LOCKSTEP) as srv:
        assert srv.pty_path is not None
        with Driver(srv.pty_path) as drv:
            assert drv.connect().found_open is False  # a controller waiting for SYNC0
        _leave_session_open(srv.pty_path)  # a client that died without CLOSE
        with Driver(srv.pty_path) as drv:
            info = drv.connect()
    assert info.found_open is True  # it answered SYNC with SIPs, and was closed first
