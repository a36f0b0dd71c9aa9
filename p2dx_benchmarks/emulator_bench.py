"""Emulator cost per simulated second (physics, collisions, sonar, SIP building and the truth
row), with the device open and the robot wandering as a mission drives it, on the office world
and on AMRISim's AMROffice.map (23,000 points and 243 lines: about 93,000 segments).

The physics runs through an :class:`EmulatorSession` as a link drives it. Each world runs three
ways side by side: block stepping with the indexed geometry of :class:`World` (the emulator as
it is), the same world stepped one physics step at a time (``stepping="reference"``, the
emulator before block stepping), and block stepping with the brute-force geometry of
:class:`ReferenceWorld`, so one run gives both ratios. AMROffice.map is not shipped (it is
AMRISim's): it is read from $P2DX_AMROFFICE_MAP, or $AMRISIM/AMROffice.map; without either its
figures are skipped.
"""

from __future__ import annotations

import io
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p2dx_benchmarks.stats import summarize
from p2dx_bridge.commands import Command, encode_command
from p2dx_bridge.framing import encode_frame
from p2dx_maps.world_reference import reference_of
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.session import EmulatorSession

__all__ = ["EmulatorBenchOptions", "run_emulator_bench", "amroffice_map", "emulator_cost"]

_CRUISE_MM_S = 400
_TURN_DEG_S = 40


@dataclass(frozen=True, slots=True)
class EmulatorBenchOptions:
    """How much to simulate: sim_seconds per repeat on the office world, amroffice_seconds
    on AMROffice.map; the brute-force side runs reference_seconds (it is slow on the big map)."""

    sim_seconds: float = 20.0
    amroffice_seconds: float = 20.0
    reference_seconds: float = 5.0
    repeats: int = 5


def amroffice_map() -> Path | None:
    """AMRISim's AMROffice.map from $P2DX_AMROFFICE_MAP or $AMRISIM, if it is there."""
    explicit = os.environ.get("P2DX_AMROFFICE_MAP")
    if explicit:
        return Path(explicit) if Path(explicit).is_file() else None
    root = os.environ.get("AMRISIM")
    if root and (Path(root) / "AMROffice.map").is_file():
        return Path(root) / "AMROffice.map"
    return None


def _open(emu: Emulator) -> None:
    """Open a session and enable the motors, as a client would."""
    for frame in (encode_frame(0), encode_frame(1), encode_frame(2)):
        emu.device.receive(frame, emu.t)
    emu.device.receive(encode_command(Command.OPEN), emu.t)
    emu.on_open()
    emu.device.receive(encode_command(Command.ENABLE, 1), emu.t)


def _command_bytes(v_mm_s: int, w_deg_s: int) -> bytes:
    return encode_command(Command.VEL, v_mm_s) + encode_command(Command.RVEL, w_deg_s)


# the client's two possible cycles, encoded once: only the device's side is timed
_CRUISE = _command_bytes(_CRUISE_MM_S, 0)
_TURN = {1: _command_bytes(0, _TURN_DEG_S), -1: _command_bytes(0, -_TURN_DEG_S)}


def _wander(emu: Emulator) -> None:
    """One client cycle: cruise, turn away from the nearer side when the front closes in.
    The client's own work is kept to a few lookups, since it is timed with the emulator."""
    r = emu.device.last_ranges_mm
    if min(r[2], r[3], r[4], r[5]) >= 900.0:  # the front discs
        data = _CRUISE
    else:  # away from the nearer side: left discs 0, 1; right discs 6, 7
        data = _TURN[1 if min(r[0], r[1]) > min(r[6], r[7]) else -1]
    emu.device.receive(data, emu.t)


def emulator_cost(world: str, sim_seconds: float, reference: bool = False,
                  stepping: str = "block") -> float:
    """ms of CPU per simulated second of one wandering run on ``world`` (a name or a .map
    path); ``reference``: with the brute-force geometry; ``stepping``: "block" or
    "reference" (every physics step on its own)."""
    truth = io.StringIO()
    emu = Emulator(EmulatorSettings(world=world, stepping=stepping), truth=truth)
    emu.world = reference_of(emu.world) if reference else emu.world.prepare()
    _open(emu)
    session = EmulatorSession(emu, lambda _sip: None)
    session.on_sip_sent = lambda: _wander(emu)
    steps = int(round(sim_seconds / emu.settings.physics_dt_s))
    t0 = time.process_time()
    session.run_steps(steps)
    cpu = time.process_time() - t0
    return cpu / sim_seconds * 1000.0


def _side_by_side(world: str, seconds: float, ref_seconds: float,
                  repeats: int) -> dict[str, Any]:
    after: list[float] = []
    by_step: list[float] = []
    for _ in range(repeats):  # alternated, so both see the same load
        after.append(emulator_cost(world, seconds))
        by_step.append(emulator_cost(world, seconds, stepping="reference"))
    before = [emulator_cost(world, ref_seconds, reference=True)
              for _ in range(max(1, repeats // 2))]
    fa = summarize(after, "ms per simulated s")
    fs = summarize(by_step, "ms per simulated s")
    fb = summarize(before, "ms per simulated s")
    return {"cost_ms_per_sim_s": fa.as_dict(), "step_by_step_ms_per_sim_s": fs.as_dict(),
            "ratio_steps_blocks": fs.median / fa.median,
            "reference_ms_per_sim_s": fb.as_dict(),
            "speedup_alone": 1000.0 / fa.median, "ratio_before_after": fb.median / fa.median}


def run_emulator_bench(opts: EmulatorBenchOptions) -> dict[str, Any]:
    """Median and spread of the emulator's CPU cost (ms per simulated second), indexed and
    brute-force geometry, office and (if found) AMROffice.map."""
    out = _side_by_side("office", opts.sim_seconds, opts.reference_seconds, opts.repeats)
    path = amroffice_map()
    if path is None:
        out["amroffice"] = {"skipped": "AMROffice.map not found: set AMRISIM or "
                                       "P2DX_AMROFFICE_MAP"}
    else:
        out["amroffice"] = _side_by_side(str(path), opts.amroffice_seconds,
                                         opts.reference_seconds, opts.repeats)
    out["amroffice"]["map"] = str(path) if path else None
    return out


def _main() -> None:
    """Print the figures (python -m p2dx_benchmarks.emulator_bench)."""
    res = run_emulator_bench(EmulatorBenchOptions(repeats=3))
    for name, fig in (("office", res), ("amroffice", res["amroffice"])):
        if "cost_ms_per_sim_s" in fig:
            print(f"{name}: {fig['cost_ms_per_sim_s']['median']:.3g} ms/sim s "
                  f"(step by step {fig['step_by_step_ms_per_sim_s']['median']:.3g}, "
                  f"x{fig['ratio_steps_blocks']:.2f}; "
                  f"brute force {fig['reference_ms_per_sim_s']['median']:.3g}, "
                  f"x{fig['ratio_before_after']:.1f})")
        else:
            print(f"{name}: {fig.get('skipped')}")


if __name__ == "__main__":
    _main()
