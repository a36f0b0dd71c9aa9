"""`p2dx sim --battery V0[,DROP_PER_HOUR]`: the emulated battery's voltage in every SIP's
BATTERY and BATTERYX10, following the controller's simulated clock; bad values are usage
errors; a host reading a real `p2dx sim` over its pty sees the voltage."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

import p2dx_bridge.sip as sip_codec
import sim_device.device as device_module
from fusion_runtime.cli.common import join_negative_values
from fusion_runtime.cli.main import build_parser
from fusion_runtime.cli.sim import emulator_settings
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_bridge.framing import Frame, FrameDecoder
from p2dx_bridge.sip import Sip, decode_sip
from sim_device.emulator import Emulator
from sim_device.session import EmulatorSession
from tests.support.c_twins import use_built_c
from tests.support.emulated import wait_until
from tests.support.rawclient import OPEN_INT1, PULSE, SYNC0, SYNC1, SYNC2

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def _sim_args(*argv: str) -> object:
    return build_parser().parse_args(join_negative_values(["sim", "--world", "open_room", *argv]))


def _sips(argv: list[str], seconds: float) -> list[Sip]:
    """The SIPs an in-process emulator built from the `p2dx sim` options ``argv`` sends over
    ``seconds`` of simulated session time (block stepping, no host answering)."""
    emu = Emulator(emulator_settings(_sim_args(*argv)))  # type: ignore[arg-type]
    out = bytearray()
    session = EmulatorSession(emu, out.extend)
    for packet in (SYNC0, SYNC1, SYNC2, OPEN_INT1, PULSE):
        session.feed(packet)
    session.run_steps(round(seconds / emu.settings.physics_dt_s))
    frames = [ev for ev in FrameDecoder().feed(bytes(out)) if isinstance(ev, Frame)]
    return [decode_sip(f) for f in frames if f.packet_id in (0x32, 0x33)]


def _volts(v0: float, drop_per_h: float, t_s: float) -> float:
    """The model, from the option's numbers: linear drop, never below 0 V."""
    return max(0.0, v0 - drop_per_h * t_s / 3600.0)


@pytest.fixture(params=["native", "python"])
def sip_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Both ways a SIP is built: the C twins, and the Python references they stand in for."""
    if request.param == "native":  # the built C, even under P2DX_PURE_PYTHON=1
        use_built_c(monkeypatch, "emulator", "framing")
    if request.param == "python":
        monkeypatch.setattr(device_module, "_sip_values", None)
        monkeypatch.setattr(sip_codec, "_c_sip_frame", None)
    return str(request.param)


def test_without_battery_the_sip_says_13_volts_as_before(sip_path: str) -> None:
    assert emulator_settings(_sim_args()).battery is None  # type: ignore[arg-type]
    sips = _sips([], 1.0)
    assert len(sips) == 10
    assert {(s.battery, s.battery_x10) for s in sips} == {(130, 130)}


def test_battery_voltage_at_start_and_its_drop_with_simulated_time(sip_path: str) -> None:
    v0, drop = 12.0, 36.0  # 0.01 V per simulated second: 0.6 V over the minute
    sips = _sips(["--battery", f"{v0},{drop}"], 60.0)
    assert len(sips) == 600
    first, last = sips[0], sips[-1]
    assert first.uc_time_ms == 100 and last.uc_time_ms == 60_000
    assert (first.battery, first.battery_x10) == (120, 120)  # 11.999 V
    assert (last.battery, last.battery_x10) == (114, 114)  # 11.4 V after 60 s
    previous = math.inf
    for s in sips:
        assert s.uc_time_ms is not None
        expected = _volts(v0, drop, s.uc_time_ms / 1000.0)
        assert abs(s.battery_x10 / 10.0 - expected) <= 0.05 + 1e-9
        assert s.battery == s.battery_x10
        assert s.battery_x10 <= previous
        previous = s.battery_x10


def test_one_simulated_hour_drops_by_the_rate() -> None:
    # the example of the option's help: 12.0 V at start, 11.5 V an hour later
    settings = emulator_settings(_sim_args("--battery", "12.0,0.5"))  # type: ignore[arg-type]
    battery = settings.battery
    assert battery is not None
    assert battery.decivolts(0.0) == 120
    assert battery.decivolts(1800.0) == 118  # 11.75 V
    assert battery.decivolts(3600.0) == 115
    assert battery.decivolts(24 * 3600.0) == 0 and battery.decivolts(1e9) == 0  # never below 0


def test_battery_runs_flat_and_stays_at_zero(sip_path: str) -> None:
    v0, drop = 0.5, 1800.0  # 0.5 V per second: flat after 1 s
    sips = _sips(["--battery", f"{v0},{drop}"], 3.0)
    for s in sips:
        assert s.uc_time_ms is not None
        expected = _volts(v0, drop, s.uc_time_ms / 1000.0)
        assert abs(s.battery_x10 / 10.0 - expected) <= 0.05 + 1e-9
    assert all((s.battery, s.battery_x10) == (0, 0) for s in sips if s.uc_time_ms >= 1000)  # type: ignore[operator]


def test_a_voltage_past_one_byte_saturates_battery_but_not_batteryx10(sip_path: str) -> None:
    sips = _sips(["--battery", "48"], 0.5)
    assert sips and {(s.battery, s.battery_x10) for s in sips} == {(255, 480)}
    huge = _sips(["--battery", "1e9"], 0.2)
    assert {(s.battery, s.battery_x10) for s in huge} == {(255, 0xFFFF)}


@pytest.mark.parametrize("value", ["abc", "-1", "12,-3", "nan", "inf", "12,nan", "12,1,2", ""])
def test_bad_battery_values_are_one_line_usage_errors(value: str) -> None:
    proc = subprocess.run(P2DX + ["sim", "--no-pty", "--tcp", "127.0.0.1:0", "--seconds", "0.5",
                                  "--battery", value],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "--battery" in err and "\n" not in err and "Traceback" not in err


def test_a_host_reads_the_voltage_from_a_real_lockstep_sim(tmp_path: Path) -> None:
    link = tmp_path / "pty"
    log = (tmp_path / "sim.out").open("w")
    proc = subprocess.Popen(P2DX + ["sim", "--world", "open_room", "--battery", "11.2",
                                    "--lockstep", "--link", str(link), "--seconds", "60"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        assert wait_until(link.exists, timeout_s=15.0), (tmp_path / "sim.out").read_text()
        with Driver(str(link), DriverSettings(enable_motors=False)) as drv:
            drv.connect()
            got = 0
            deadline = time.monotonic() + 10.0
            while got < 5 and time.monotonic() < deadline:
                if drv.wait_sip(1.0) is not None:
                    got += 1
            assert got == 5
            st = drv.state
            assert st is not None
            assert st.battery_v == pytest.approx(11.2, abs=0.05)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        finally:
            log.close()
    assert proc.returncode == 0
