"""The emulator's C twins (``sim_device/_emulator.c``): where a block ends, the sonar's firing
schedule of a block, and the SIP's raw values. Each is None when the extension is not built
(an install without a C compiler) or when ``P2DX_PURE_PYTHON=1`` (or ``P2DX_PYTHON_EMULATOR=1``)
asks for the Python references, which then run instead (to compare)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from p2dx_records.accel import load

__all__ = ["EMULATOR", "PYTHON_EMULATOR", "event_steps", "firings", "sip_values"]

#: the extension, or None with the reason (p2dx_records.accel)
EMULATOR = load("sim_device._emulator", alias="P2DX_PYTHON_EMULATOR")
#: the Python references run (the extension not built, or turned off)
PYTHON_EMULATOR = EMULATOR.module is None

event_steps: Callable[[float, float, float, int, float, float, float, float],
                      tuple[int, float, float]] | None = None
firings: Callable[..., tuple[Any, ...]] | None = None
sip_values: Callable[..., tuple[Any, ...] | None] | None = None
if EMULATOR.module is not None:
    event_steps = EMULATOR.module.event_steps
    firings = EMULATOR.module.firings
    sip_values = EMULATOR.module.sip_values
