"""The emulator's ground truth and SIPs along a fixed command script equal the figures the
emulator produced before the fast geometry (tests/sim/data/scripted_run_before.json, written by
tests/support/scripted_run.py run on the code before that change); and, independently of that
recording, the SIPs are well-formed ARCOS packets, one per 100 ms, and the office run moves as
its commands and the motion limits say (ARCOS.md's layout, factors and defaults)."""

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import tests.support.scripted_run as scripted_run
from sim_device.emulator import EmulatorSettings
from sim_device.session import EmulatorSession
from tests.support.scripted_run import (
    COLUMNS,
    SCENARIOS,
    Scenario,
    assert_rows_match,
    scripted_rows,
)

BEFORE = json.loads((Path(__file__).with_name("data") / "scripted_run_before.json")
                    .read_text(encoding="utf-8"))


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_truth_rows_and_sips_match_the_emulator_before(scenario: Scenario) -> None:
    assert BEFORE["columns"] == list(COLUMNS)
    want = BEFORE[scenario.name]
    got = scripted_rows(scenario)
    assert_rows_match(got["rows"], want["rows"], rel_tol=1e-9, abs_tol=1e-6)
    assert got["sips"] == want["sips"]
    assert got["sip_sha256"] == want["sip_sha256"]


def test_the_script_exercises_contact_and_stall() -> None:
    office = BEFORE["office"]["rows"]
    col = {c: i for i, c in enumerate(COLUMNS)}
    assert max(r[col["collisions"]] for r in office) > 0
    assert any(r[col["stall"]] for r in office) and not all(r[col["stall"]] for r in office)


# --- the run's behaviour against ARCOS.md and the commands, not against a recording ----------

DT = EmulatorSettings().physics_dt_s
DIST_CONV = 0.84  # mm per XPOS/YPOS unit, p2dx (ARCOS.md 4.7)
ANGLE_UNIT = 2 * math.pi / 4096  # rad per THPOS unit (ARCOS.md 4.2)
DIFF_CONV = 0.0056  # p2dx DiffConvFactor (ARCOS.md 4.7)
ACCEL = 300.0  # mm/s², AMRISim's session default TransAccel (ARCOS.md 6.4)
SIP_CYCLE_S = 0.1  # ARCOS.md 7


def _checksum(body: bytes) -> int:
    """ARCOS.md 1.2 written out: big-endian pairs summed mod 65536, an odd last byte XORed."""
    acc = 0
    for i in range(0, len(body) - 1, 2):
        acc = (acc + (body[i] << 8 | body[i + 1])) & 0xFFFF
    return acc ^ body[-1] if len(body) % 2 else acc


def _s16(sip: bytes, at: int) -> int:
    return int.from_bytes(sip[at:at + 2], "little", signed=True)


def _run_with_sips(scenario: Scenario, monkeypatch: pytest.MonkeyPatch
                   ) -> tuple[dict[str, Any], list[bytes]]:
    """scripted_rows, plus every SIP's bytes as the session sent them."""
    sent: list[bytes] = []

    class Recording(EmulatorSession):
        def __init__(self, emu: Any, send_out: Callable[[bytes], None], *a: Any,
                     **kw: Any) -> None:
            def both(data: bytes) -> None:
                sent.append(bytes(data))
                send_out(data)
            super().__init__(emu, both, *a, **kw)

    monkeypatch.setattr(scripted_run, "EmulatorSession", Recording)
    return scripted_rows(scenario), sent


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_one_well_formed_sip_per_cycle(scenario: Scenario,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    got, sips = _run_with_sips(scenario, monkeypatch)
    assert got["sips"] == len(sips) == round(scenario.seconds / SIP_CYCLE_S)
    assert len(got["rows"]) == len(sips)
    for sip in sips:
        assert sip[:2] == b"\xfa\xfb" and sip[2] == len(sip) - 3
        assert _checksum(sip[3:-2]) == int.from_bytes(sip[-2:], "big")
        assert len(sip) == 41 + 3 * sip[22]  # AMRISim layout, count 38 + 3N (ARCOS.md 4.1)
        moving = _s16(sip, 10) != 0 or _s16(sip, 12) != 0
        assert sip[3] == (0x33 if moving else 0x32)


def test_office_run_follows_the_commands_and_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    office = next(s for s in SCENARIOS if s.name == "office")
    got, sips = _run_with_sips(office, monkeypatch)
    rows = got["rows"]
    col = {c: i for i, c in enumerate(COLUMNS)}
    at = {round(r[col["t"]] / SIP_CYCLE_S): (r, sip) for r, sip in zip(rows, sips, strict=True)}

    # No odometry error: XPOS/YPOS/THPOS are the true pose in protocol units (16-bit wrap).
    for r, sip in zip(rows, sips, strict=True):
        assert abs(_s16(sip, 4) * DIST_CONV - r[col["x_mm"]]) <= DIST_CONV / 2 + 1e-9
        assert abs(_s16(sip, 6) * DIST_CONV - r[col["y_mm"]]) <= DIST_CONV / 2 + 1e-9
        dth = (_s16(sip, 8) * ANGLE_UNIT - r[col["th_rad"]] + math.pi) % (2 * math.pi) - math.pi
        assert abs(dth) <= ANGLE_UNIT / 2 + 1e-9

    # 0..3 s, VEL 400 from rest: the wheels gain 300 mm/s² × 0.1 s per SIP up to 400 and the
    # robot runs straight along x (continuous-time distance within half a step's travel).
    for k in range(1, 31):
        r, sip = at[k]
        t = k * SIP_CYCLE_S
        v = min(ACCEL * t, 400.0)
        assert _s16(sip, 10) == _s16(sip, 12) == round(v)
        ramp = 400.0 / ACCEL
        x = ACCEL * t * t / 2 if t <= ramp else 400.0 * t - 400.0 * ramp / 2
        assert abs(r[col["x_mm"]] - x) <= 400.0 * DT / 2 + 1e-6
        assert r[col["y_mm"]] == 0.0 and r[col["th_rad"]] == 0.0

    # 4..6 s, VEL 400 and RVEL -12: -12 °/s and 400 mm/s along the arc; the wheels are
    # v ∓ ω/DiffConv (ARCOS.md 4.2) and ROTVEL -120 (0.1 °/s).
    omega = math.radians(-12.0)
    for k0 in (40, 50):
        (a, _), (b, _) = at[k0], at[k0 + 10]
        assert math.degrees(b[col["th_rad"]] - a[col["th_rad"]]) == pytest.approx(-12.0, abs=0.01)
        arc = sum(math.hypot(at[k + 1][0][col["x_mm"]] - at[k][0][col["x_mm"]],
                             at[k + 1][0][col["y_mm"]] - at[k][0][col["y_mm"]])
                  for k in range(k0, k0 + 10))
        assert arc == pytest.approx(400.0, abs=0.02)  # chords of 1.2° arcs: 0.007 short
    for k in range(40, 61):
        sip = at[k][1]
        assert (_s16(sip, 10), _s16(sip, 12)) == (round(400 - omega / DIFF_CONV),
                                                  round(400 + omega / DIFF_CONV)) == (437, 363)
        assert _s16(sip, 23 + 3 * sip[22] + 8) == -120
        assert at[k][0][col["collisions"]] == 0

    # VEL2 0x1408 at 31 s: left 0x14 and right 0x08 × Vel2Divisor 20 (ARCOS.md 1.5, 4.7), held
    # once the wheels have ramped from 500 (before the wall at 32.5 s).
    for k in (321, 322, 323):
        assert (_s16(at[k][1], 10), _s16(at[k][1], 12)) == (0x14 * 20, 0x08 * 20)

    # STOP at 34 s: the wheels are at rest no later than the 300 mm/s² decel from 400 mm/s
    # allows (one SIP cycle of slack); after that the body stays put (the heading settles by
    # less than a THPOS unit) and every SIP reports the same pose.
    stop_by = round((34.0 + 400.0 / ACCEL) / SIP_CYCLE_S) + 1
    end, end_sip = at[len(rows)]
    for k in range(stop_by, len(rows) + 1):
        r, sip = at[k]
        assert _s16(sip, 10) == _s16(sip, 12) == 0 and sip[3] == 0x32
        assert sip[4:10] == end_sip[4:10]
        assert r[col["x_mm"]] == pytest.approx(end[col["x_mm"]], abs=1e-9)
        assert r[col["y_mm"]] == pytest.approx(end[col["y_mm"]], abs=1e-9)
        assert r[col["th_rad"]] == pytest.approx(end[col["th_rad"]], abs=ANGLE_UNIT / 2)
    assert got["collisions"] == end[col["collisions"]] > 0
