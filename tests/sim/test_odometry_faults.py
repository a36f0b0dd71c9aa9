"""Odometry that lies as a real Pioneer's does: a systematic bias per wheel and on the track
(--odometry-bias), and a kidnap that moves the body without telling the odometry
(--kidnap-at/--kidnap-to). Driven through the real driver over a pty in lockstep; the
truth is the emulator's own pose."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from p2dx_bridge.driver import Driver
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator, settle

LOCKSTEP = ServeOptions(lockstep=True, lockstep_timeout_s=0.5)
P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def _drive(drv: Driver, srv: object, seconds: float, vel: int, rvel: int) -> None:
    """Command (vel mm/s, rvel deg/s) every SIP for ``seconds`` of session time."""
    emu = srv.emu  # type: ignore[attr-defined]
    until = emu.session_t + seconds
    while emu.session_t < until:
        assert drv.wait_sip(1.0) is not None
        drv.drive(vel, rvel)


def test_a_longer_left_wheel_reads_as_a_turn_the_body_never_made() -> None:
    # straight ahead for 3 s at 300 mm/s: the left wheel reads 2 % long, the right 2 % short
    settings = EmulatorSettings(world="open_room", pose=(0.0, 0.0, 0.0),
                                odometry_bias=(1.02, 0.98, 1.0))
    with running_emulator(settings, LOCKSTEP) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _drive(drv, srv, 3.0, 300, 0)
            settle(drv)
            st = drv.state
            assert st is not None
            x0, y0, th0 = srv.emu.robot.true_pose
            travelled = math.hypot(x0, y0)
            assert travelled > 500.0 and abs(th0) < math.radians(0.5)  # truth: straight
            # the odometry turned right: (dr - dl) / track with dl 2 % long, dr 2 % short
            track = srv.emu.robot.geometry.track_mm
            expected = -0.04 * travelled / track
            assert st.heading_rad == pytest.approx(expected, rel=0.1)


def test_the_track_factor_scales_every_turn_the_odometry_sees() -> None:
    settings = EmulatorSettings(world="open_room", odometry_bias=(1.0, 1.0, 1.05))
    with running_emulator(settings, LOCKSTEP) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _drive(drv, srv, 2.0, 0, 30)
            settle(drv)
            st = drv.state
            assert st is not None
            true_turn = srv.emu.robot.true_pose[2] - srv.emu.world.start[2]
            assert abs(true_turn) > math.radians(30)
            # a longer track: the odometry sees the turn 5 % smaller
            assert st.heading_rad == pytest.approx(true_turn / 1.05, rel=0.02)


def test_a_kidnap_moves_the_body_and_leaves_the_odometry_alone() -> None:
    settings = EmulatorSettings(world="open_room", pose=(0.0, 0.0, 0.0), kidnap_at_s=1.0,
                                kidnap_to=(1500.0, -800.0, 90.0))
    with running_emulator(settings, LOCKSTEP) as srv:
        with Driver(srv.pty_path) as drv:
            drv.connect()
            _drive(drv, srv, 0.5, 0, 0)
            assert srv.emu.kidnaps == 0
            _drive(drv, srv, 1.5, 0, 0)
            assert srv.emu.kidnaps == 1
            x, y, th = srv.emu.robot.true_pose
            assert (x, y) == pytest.approx((1500.0, -800.0), abs=1.0)
            assert th == pytest.approx(math.pi / 2, abs=1e-6)
            st = drv.state
            assert st is not None
            assert math.hypot(st.x_mm, st.y_mm) < 1.0  # the odometry never moved
            _drive(drv, srv, 1.0, 200, 0)  # it drives on from where it was put
            assert srv.emu.robot.true_pose[1] > -800.0 + 100.0
            assert srv.emu.kidnaps == 1  # once per run


@pytest.mark.parametrize("fields, word", [
    ({"odometry_bias": (1.0, 3.0, 1.0)}, "odometry_bias"),
    ({"kidnap_at_s": 5.0}, "kidnap_to"),
    ({"kidnap_to": (0.0, 0.0, 0.0)}, "kidnap_at_s"),
])
def test_settings_that_cannot_be_used_name_their_field(fields: dict[str, object],
                                                      word: str) -> None:
    with pytest.raises(ValueError, match=word):
        Emulator(EmulatorSettings(world="open_room", **fields))  # type: ignore[arg-type]


@pytest.mark.parametrize("args, word", [
    (["--odometry-bias", "1.01,0.99"], "--odometry-bias"),
    (["--odometry-bias", "1,x,1"], "--odometry-bias"),
    (["--kidnap-at", "5"], "--kidnap-to"),
    (["--kidnap-to", "1,2,3"], "--kidnap-at"),
    (["--kidnap-at", "5", "--kidnap-to", "1"], "--kidnap-to"),
])
def test_sim_options_that_cannot_be_used_exit_2_naming_the_option(args: list[str],
                                                                  word: str) -> None:
    out = subprocess.run([*P2DX, "sim", "--seconds", "0.1", *args], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 2
    assert word in out.stderr and "Traceback" not in out.stderr
