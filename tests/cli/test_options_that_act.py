"""An option that would do nothing is refused with one line naming it (exit 2)."""

from __future__ import annotations

import dataclasses
import socket

import pytest

from fusion_runtime.cli.main import main
from fusion_runtime.cli.progress import LinkRateWarning, RecoveryNote
from fusion_runtime.records import HealthSample
from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator


@pytest.mark.parametrize(("argv", "named"), [
    (["sim", "--stall-ms", "300"], "--stall-ms does nothing without --stall-every"),
    (["sim", "--stall-every", "2"], "--stall-every does nothing without --stall-ms"),
    (["sim", "--reopen-after", "1"], "--reopen-after does nothing without --close-after"),
    (["sim", "--lockstep-timeout", "0.5"], "--lockstep-timeout does nothing without --lockstep"),
    (["demo", "--scenario", "common-objective", "--world", "corridor"], "--world"),
    (["demo", "--scenario", "common-objective", "--goal", "-3,2", "--drop", "0.1"],
     "--goal, --drop: not used by --scenario common-objective"),
    (["demo", "--scenario", "common-objective", "--record", "x.mcap"], "--record"),
])
def test_option_without_effect_is_refused(argv: list[str], named: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert named in err
    assert len(err.strip().splitlines()) == 1


def _health(rate_hz: float, link: str = "connected") -> HealthSample:
    return HealthSample(t=0.0, link=link, sip_rate_hz=rate_hz, checksum_errors=0, resyncs=0,
                        skipped_bytes=0, cycle_p50_us=0.0, cycle_p99_us=0.0, late_cycles=0,
                        cycles=0, telemetry_dropped=0, rejected_inputs=0)


def test_link_rate_warning_once_after_a_slow_stretch(capsys: pytest.CaptureFixture[str]) -> None:
    warn = LinkRateWarning(expected_hz=10.0)
    for rate in (9.9, 6.0, 6.1, 10.0, 6.0, 6.2):  # a short dip is not a slow link
        warn.on_health(_health(rate))
    assert not warn.warned and capsys.readouterr().err == ""
    warn.on_health(_health(6.0))
    err = capsys.readouterr().err
    assert warn.warned and "carries 6.0 SIPs/s of the 10" in err and "link.baud" in err
    for _ in range(5):
        warn.on_health(_health(5.0))
    assert capsys.readouterr().err == ""  # said once
    quiet = LinkRateWarning()
    for _ in range(10):
        quiet.on_health(_health(0.0, link="lost"))  # a lost link has its own message
    assert not quiet.warned


def test_recovery_note_says_each_recovery_turn_once(capsys: pytest.CaptureFixture[str]) -> None:
    note = RecoveryNote()
    base = _health(10.0)
    note.on_health(base)
    assert capsys.readouterr().err == ""
    for _ in range(3):  # the same recovery, seen in three health samples
        note.on_health(dataclasses.replace(base, recoveries=1))
    err = capsys.readouterr().err
    assert err.count("turning on the spot") == 1 and "recovery 1 of" in err
    note.on_health(dataclasses.replace(base, recoveries=2))
    assert "recovery 2 of" in capsys.readouterr().err


def test_an_emulator_fault_rate_out_of_range_names_its_option(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--corrupt", "2"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "p2dx sim: --corrupt must be within 0..1, got 2.0"


def test_a_busy_listen_port_is_one_line_and_exit_2_not_a_traceback(
        capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy, running_emulator(
            EmulatorSettings(world="open_room"), ServeOptions(lockstep=True)) as srv:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        assert srv.pty_path is not None
        code = main(["run", "--port", srv.pty_path, "--goal", "500,0", "--listen", endpoint])
    err = capsys.readouterr().err
    assert code == 2
    assert f"telemetry: Zenoh listen endpoint {endpoint} is already in use" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
