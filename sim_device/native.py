"""The emulator's C twins (``sim_device/_emulator.c``): where a block ends, the sonar's firing
schedule of a block, and the SIP's raw values. Each is None when the extension is not built
(an install without a C compiler) or when ``P2DX_PYTHON_EMULATOR=1`` asks for the Python
references, which then run instead (to compare)."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

__all__ = ["PYTHON_EMULATOR", "event_steps", "firings", "sip_values"]

#: P2DX_PYTHON_EMULATOR=1: the Python references even with the C twins built
PYTHON_EMULATOR = os.environ.get("P2DX_PYTHON_EMULATOR", "") not in ("", "0")

event_steps: Callable[[float, float, float, int, float, float, float, float],
                      tuple[int, float, float]] | None = None
firings: Callable[..., tuple[Any, ...]] | None = None
sip_values: Callable[..., tuple[Any, ...] | None] | None = None
if not PYTHON_EMULATOR:
    try:  # built by the install if it can
        from sim_device._emulator import event_steps, firings, sip_values
    except ImportError:  # pragma: no cover - without a compiler the Python references run
        event_steps = firings = sip_values = None
