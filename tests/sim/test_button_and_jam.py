"""Emulator faults for the runtime's watchdogs: the MOTORS button (--motors-off-at/--motors-on-at),
wheels jammed against a box (--jam-at/--jam-for), and the device abandoning a stale partial
packet. Driven through the real driver over a pty in lockstep."""

from __future__ import annotations

import subprocess
import sys

import pytest

from p2dx_bridge.driver import Driver
from p2dx_bridge.framing import encode_frame
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.faults import FaultSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

LOCKSTEP = ServeOptions(lockstep=True, lockstep_timeout_s=0.5)
P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def _drive(drv: Driver, until_s: float, srv: object, vel: int = 200) -> tuple[bool, bool, float]:
    """Command ``vel`` every SIP until the emulator's session time reaches ``until_s``;
    (motors on, stalled, v mm/s) of the last SIP."""
    emu = srv.emu  # type: ignore[attr-defined]
    assert emu.session_t < until_s, "already past that time"
    while emu.session_t < until_s:
        assert drv.wait_sip(1.0) is not None
        drv.drive(vel, 0)
    assert drv.wait_sip(1.0) is not None
    st = drv.state
    assert st is not None
    return bool(st.motors_enabled), bool(st.stall_left and st.stall_right), st.v_mm_s


def test_motors_button_off_refuses_enable_until_it_is_pressed_again() -> None:
    faults = FaultSettings(motors_off_at_s=2.0, motors_on_at_s=4.0)
    with running_emulator(EmulatorSettings(world="open_room", faults=faults), LOCKSTEP) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            motors, _, v = _drive(drv, 1.5, srv)
            assert motors and v > 100
            motors, _, v = _drive(drv, 3.0, srv)
            assert not motors and abs(v) < 50  # motors off, stopped
            drv.send(4, 1)  # ENABLE 1 while the button holds them off: refused
            motors, _, _ = _drive(drv, 3.5, srv)
            assert not motors and srv.emu.device.counters.enable_refused >= 1
            motors, _, v = _drive(drv, 5.5, srv)
            assert motors and v > 100  # pressed again at 4 s: moving
        c = srv.emu.faults.counters
        assert (c.motors_off, c.motors_on) == (1, 1)


def test_jam_stalls_forward_motion_and_lets_the_robot_reverse() -> None:
    faults = FaultSettings(jam_at_s=2.0, jam_for_s=2.0)
    with running_emulator(EmulatorSettings(world="open_room", faults=faults), LOCKSTEP) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _drive(drv, 1.5, srv)
            _, stalled, v = _drive(drv, 2.5, srv)
            assert stalled and abs(v) < 1  # stall bits, wheels still
            x0 = srv.emu.robot.true_pose[0]
            _, stalled, _ = _drive(drv, 3.2, srv, vel=-150)
            assert not stalled and srv.emu.robot.true_pose[0] < x0 - 20
            _, stalled, v = _drive(drv, 5.5, srv)  # the jam ends 2 s after it began
            assert not stalled and v > 100
        assert srv.emu.robot.collisions == 0  # a jam is not a collision with the world
        assert srv.emu.faults.counters.jams == 1


def test_device_abandons_a_partial_packet_after_a_gap() -> None:
    emu = Emulator(EmulatorSettings(world="open_room"))
    dev = emu.device
    dev.receive(b"\xfa\xfb\xc8\x0bjunk", 0.0)  # a count byte corrupted to 200
    assert dev.decoder.pending
    dev.receive(encode_frame(0), 0.2)  # SYNC0 after 200 ms: must not be swallowed
    assert dev.take_output() == encode_frame(0)
    assert dev.state.value == "got-sync0"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--motors-on-at", "5"], "--motors-on-at needs --motors-off-at"),
        (["--motors-off-at", "5", "--motors-on-at", "3"], "later than"),
        (["--jam-for", "2"], "--jam-for needs --jam-at"),
        (["--jam-at", "-1"], "--jam-at must not be negative"),
    ],
)
def test_fault_option_mistakes_are_one_line(argv: list[str], needle: str) -> None:
    proc = subprocess.run(P2DX + ["sim", "--no-pty", "--tcp", "127.0.0.1:0", *argv],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
