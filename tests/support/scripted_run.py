"""A fixed command script played against the emulator without I/O: ground-truth rows and SIP
bytes of every SIP cycle, for comparing the emulator before and after a change.

Runnable as a script (``python tests/support/scripted_run.py OUT.json``) so the expected
figures can be produced by another checkout's code: it imports only ``sim_device`` and
``p2dx_bridge``. Times in simulated s, speeds in mm/s and deg/s as ARCOS takes them.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p2dx_bridge.commands import Command, encode_command
from p2dx_bridge.framing import encode_frame
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.session import EmulatorSession

__all__ = ["SCENARIOS", "COLUMNS", "Scenario", "scripted_rows", "assert_rows_match", "main"]

COLUMNS = ("t", "x_mm", "y_mm", "th_rad", "collisions", "in_contact", "stall", "clearance_mm",
           "sonar_min_mm")
"""The truth-file keys, in the order the rows of :func:`scripted_rows` list them."""

_DATA = Path(__file__).resolve().parents[1] / "maps" / "data"


@dataclass(frozen=True)
class Scenario:
    """One scripted run: emulator settings, simulated seconds, and (t s, command, value)
    steps; the last motion commands are resent every 0.5 s as a client's cycle would."""

    name: str
    settings: dict[str, Any]
    seconds: float
    script: tuple[tuple[float, int, int | None], ...]
    # the client sends nothing (no resend, no PULSE) in [silent_from_s, silent_to_s)
    silent_from_s: float = math.inf
    silent_to_s: float = math.inf


# Drive down the office corridor, turn, push into a wall (a collision and a stall), back off,
# steer with VEL2 and HEAD: every path of the body and the sonar in one run.
_OFFICE_SCRIPT: tuple[tuple[float, int, int | None], ...] = (
    (0.0, Command.ENABLE, 1),
    (0.0, Command.VEL, 400),
    (3.0, Command.RVEL, -12),
    (6.0, Command.RVEL, 12),
    (9.0, Command.RVEL, 0),
    (9.0, Command.VEL, 600),
    (14.0, Command.RVEL, 35),
    (18.0, Command.RVEL, 0),
    (22.0, Command.VEL, -300),
    (24.0, Command.HEAD, 180),
    (28.0, Command.VEL, 500),
    (31.0, Command.VEL2, 0x1408),  # high byte left 20, low byte right 8 (x vel2_divisor)
    (34.0, Command.STOP, None),
)

# Turn on the spot first (the map's dock faces a wall), then wander.
_TURN_FIRST: tuple[tuple[float, int, int | None], ...] = (
    (0.0, Command.ENABLE, 1),
    (0.0, Command.RVEL, 45),
    (4.0, Command.RVEL, 0),
    (4.0, Command.VEL, 350),
    (8.0, Command.RVEL, -20),
    (11.0, Command.RVEL, 10),
)

SCENARIOS: tuple[Scenario, ...] = (
    Scenario("office", {"world": "office"}, 38.0, _OFFICE_SCRIPT),
    Scenario("cluttered_noisy", {
        "world": "cluttered", "seed": 7, "sonar_model": "closest", "sonar_noise_mm": 5.0,
        "sonar_specular_prob": 0.3, "sonar_throwaway_prob": 0.5, "odometry_error": 0.01,
    }, 20.0, _OFFICE_SCRIPT),
    Scenario("amroffice_like", {"world": str(_DATA / "amroffice_like.map"), "seed": 3},
             16.0, _TURN_FIRST),
)

_SYNC = (encode_frame(0), encode_frame(1), encode_frame(2))


def scripted_rows(scenario: Scenario, stepping: str = "block") -> dict[str, Any]:
    """One run: its truth rows (lists of the :data:`COLUMNS` values), the number of SIPs,
    the SHA-256 of all SIP bytes in order (a dropped SIP counts as empty) and every sonar
    firing as cast ((t s, [(disc, range mm), ...]) lists). The physics runs through an
    :class:`EmulatorSession` with ``stepping`` "block" or "reference" (step by step), so the
    runs between two client events are the blocks a link would run."""
    truth = io.StringIO()
    # The SIPs of the fixture predate uC TIME: compare the layout they had (AMRISim's).
    settings = {"uc_time": False, **scenario.settings, "stepping": stepping}
    emu = Emulator(EmulatorSettings(**settings), truth=truth)
    sips: list[bytes] = []
    session = EmulatorSession(emu, sips.append)
    firings: list[list[Any]] = []
    emu.on_sonar = lambda t, _pose, readings: firings.append([t, [list(r) for r in readings]])
    for frame in _SYNC:
        emu.device.receive(frame, emu.t)
    emu.device.receive(encode_command(Command.OPEN), emu.t)
    emu.on_open()
    steps = sorted(scenario.script, key=lambda s: s[0])
    last: dict[str, bytes] = {}
    next_resend = 0.5
    dt = emu.settings.physics_dt_s
    left = int(round(scenario.seconds / dt))

    def client_due(t: float) -> bool:
        return bool(steps and steps[0][0] <= t + 1e-9) or t + 1e-9 >= next_resend

    while left > 0:
        while steps and steps[0][0] <= emu.t + 1e-9:
            _, cmd, value = steps.pop(0)
            data = encode_command(cmd, value)
            emu.device.receive(data, emu.t)
            kind = "rot" if cmd in (Command.RVEL, Command.HEAD) else "trans"
            if cmd in (Command.VEL2, Command.STOP):
                last = {}
            last[kind] = data
        if emu.t + 1e-9 >= next_resend:
            next_resend += 0.5
            if not scenario.silent_from_s <= emu.t + 1e-9 < scenario.silent_to_s:
                for data in last.values():
                    emu.device.receive(data, emu.t)
                emu.device.receive(encode_command(Command.PULSE), emu.t)
        # the steps up to the client's next event, counted on the clock as the emulator sums it
        n, t = 0, emu.t
        while n < left:
            t += dt
            n += 1
            if client_due(t):
                break
        left -= session.run_steps(n, until_closed=False)
    digest = hashlib.sha256()
    for sip in sips:
        digest.update(len(sip).to_bytes(2, "little") + sip)
    rows = [[rec[c] for c in COLUMNS] for rec in map(json.loads, truth.getvalue().splitlines())]
    return {"rows": rows, "sips": len(sips), "sip_sha256": digest.hexdigest(),
            "firings": firings, "collisions": emu.robot.collisions,
            "watchdog_trips": emu.device.counters.watchdog_trips}


def assert_rows_match(got: list[list[Any]], want: list[list[Any]], rel_tol: float,
                      abs_tol: float) -> None:
    """Assert two runs' truth rows agree: floats within the tolerances, the rest equal."""
    def close(a: object, b: object) -> bool:
        if isinstance(a, float) and isinstance(b, float):
            return math.isclose(a, b, rel_tol=rel_tol, abs_tol=abs_tol)
        return a == b

    assert len(got) == len(want) > 0
    for new, old in zip(got, want, strict=True):
        bad = [c for c, a, b in zip(COLUMNS, new, old, strict=True) if not close(a, b)]
        assert not bad, f"t={old[0]}: {bad} differ: {new} vs {old}"


def main(argv: list[str]) -> int:
    """Write every scenario's rows and SIP digest to the JSON file argv[0]."""
    if len(argv) != 1:
        print("usage: scripted_run.py OUT.json", file=sys.stderr)
        return 2
    out: dict[str, Any] = {"columns": list(COLUMNS)}
    for s in SCENARIOS:
        run = scripted_rows(s)
        out[s.name] = {k: run[k] for k in ("rows", "sips", "sip_sha256")}
    text = json.dumps(out, separators=(",", ":")).replace("],[", "],\n[")
    Path(argv[0]).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
