"""Emulator cost per simulated second: physics, collisions and sonar of the office world,
with the device open and the robot driving (no I/O)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from benchmarks.stats import summarize
from sim_device.emulator import Emulator, EmulatorSettings

__all__ = ["EmulatorBenchOptions", "run_emulator_bench"]


@dataclass(frozen=True, slots=True)
class EmulatorBenchOptions:
    """How much to simulate: sim_seconds per repeat."""

    sim_seconds: float = 20.0
    repeats: int = 5


def _one(opts: EmulatorBenchOptions) -> float:
    emu = Emulator(EmulatorSettings(world="office"))
    # Open a session as a client would, then drive along the corridor.
    for frame in (b"\xfa\xfb\x03\x00\x00\x00", b"\xfa\xfb\x03\x01\x00\x01", b"\xfa\xfb\x03\x02\x00\x02",
                  b"\xfa\xfb\x03\x01\x00\x01", b"\xfa\xfb\x06\x04\x3b\x01\x00\x05\x3b",
                  b"\xfa\xfb\x06\x0b\x3b\xc8\x00\xd3\x3b"):
        emu.device.receive(frame, emu.t)
    emu.on_open()
    steps = int(round(opts.sim_seconds / emu.settings.physics_dt_s))
    t0 = time.perf_counter()
    for _ in range(steps):
        emu.step()
        if emu.sip_due():
            emu.sip_bytes()
    wall = time.perf_counter() - t0
    return wall / opts.sim_seconds * 1000.0  # ms of CPU per simulated second


def run_emulator_bench(opts: EmulatorBenchOptions) -> dict[str, Any]:
    """Median and spread of the emulator's cost (ms of wall time per simulated second)."""
    costs = [_one(opts) for _ in range(opts.repeats)]
    fig = summarize(costs, "ms per simulated s")
    return {"cost_ms_per_sim_s": fig.as_dict(), "speedup_alone": 1000.0 / fig.median}
