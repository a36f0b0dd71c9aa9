"""Emulator clock modes, models, ground truth and walls, over real ptys."""

from __future__ import annotations

import json
import time
from pathlib import Path

from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.framing import encode_frame
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator, settle
from tests.support.rawclient import ENABLE_1, OPEN_INT1, PULSE, RawClient


def _vel(v: int) -> bytes:
    mag = abs(v)
    return encode_frame(11, bytes([0x3B if v >= 0 else 0x1B, mag & 0xFF, mag >> 8]))


def _rvel(w: int) -> bytes:
    mag = abs(w)
    return encode_frame(21, bytes([0x3B if w >= 0 else 0x1B, mag & 0xFF, mag >> 8]))


def _scripted_run(seed: int, cycles: int = 40) -> list[bytes]:
    """Lockstep: answer every SIP with a scripted VEL+RVEL; return every SIP's bytes."""
    settings = EmulatorSettings(world="office", seed=seed, sonar_noise_mm=20.0)
    opts = ServeOptions(lockstep=True, lockstep_timeout_s=2.0)
    with running_emulator(settings, opts) as srv:
        c = RawClient(srv.pty_path)
        try:
            c.handshake()
            c.write(OPEN_INT1)
            c.write(ENABLE_1)
            c.write(PULSE)  # ends the connect burst: the first SIP follows it
            sips: list[bytes] = []
            k = 0
            while len(sips) < cycles:
                f = c.expect(3.0, lambda fr: fr.packet_id in (0x32, 0x33))
                assert f is not None, "lockstep emulator stopped sending SIPs"
                sips.append(f.wire)
                k += 1
                c.write(_vel(250 if k < 25 else 100) + _rvel(10 if k % 10 < 5 else -10))
            return sips
        finally:
            c.close()


def test_lockstep_is_deterministic_byte_for_byte() -> None:
    a = _scripted_run(seed=7)
    b = _scripted_run(seed=7)
    assert a == b
    assert a != _scripted_run(seed=8)  # the seed matters (sonar noise)
    assert any(s[3] == 0x33 for s in a)  # the robot really moved


def test_speed_runs_faster_than_real_time() -> None:
    settings = EmulatorSettings(world="open_room")
    with running_emulator(settings, ServeOptions(speed=5.0)) as srv:
        with Driver(srv.pty_path, DriverSettings(enable_motors=False)) as drv:
            drv.connect()
            t0 = time.monotonic()
            n = 0
            while time.monotonic() - t0 < 1.0:
                if drv.wait_sip() is not None:
                    n += 1
            # ~50 SIPs per wall second at 5x; at 1x it would be 10. Loaded machines slow the
            # emulator thread, so the bound only has to tell sped-up from real time.
            assert n >= 20


def test_p3dx_model_announces_and_encodes_its_factors() -> None:
    with running_emulator(EmulatorSettings(world="open_room", model="p3dx")) as srv:
        with Driver(srv.pty_path) as drv:
            info = drv.connect()
            assert info.subclass == "p3dx"
            assert info.params.dist_conv == 0.485
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.5:
                drv.drive(200, 0)
                drv.wait_sip()
            settle(drv)
            st = drv.state
            assert st is not None
            true_x = srv.emu.robot.true_pose[0]
            assert abs(st.x_mm - true_x) < 5  # decoded with the p3dx factor, matches truth


def test_driving_into_a_wall_stalls_without_passing_through(tmp_path: Path) -> None:
    truth = tmp_path / "truth.jsonl"
    settings = EmulatorSettings(world="corridor", pose=(0.0, 0.0, 90.0))  # facing the side wall
    fh = truth.open("w")
    emu = Emulator(settings, truth=fh)
    import threading

    from sim_device.serve import Server

    server = Server(emu, ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    try:
        with Driver(server.pty_path or "") as drv:
            drv.connect()
            stalled = False
            t0 = time.monotonic()
            while time.monotonic() - t0 < 6.0:
                drv.drive(300, 0)
                drv.wait_sip()
                st = drv.state
                if st is not None and (st.stall_left or st.stall_right):
                    stalled = True
                    break
            assert stalled, "stall bits never set while pushing a wall"
            y_true = emu.robot.true_pose[1]
            assert y_true < 1000 - 210 + 1  # front of the body never past the wall at y = 1000
    finally:
        server.stop()
        th.join(5)
        server.close()
        fh.close()
    rows = [json.loads(line) for line in truth.read_text().splitlines()]
    assert rows and rows[-1]["collisions"] >= 1
    assert any(r["stall"] for r in rows)
