"""A stand-in for the suite's per-mission function: instant, and a pure function of its spec,
so executor tests can run many "missions" and compare results without an emulator."""

from __future__ import annotations

import time
from typing import Any

from p2dx_benchmarks.suite_mission import INDEXES, MissionSpec

__all__ = ["fake_mission"]


def fake_mission(spec: MissionSpec) -> dict[str, Any]:
    """A row shaped like ``run_one``'s, its numbers derived from the seed and the method.

    It sleeps a few milliseconds that depend on the spec, so that on parallel executors the
    missions finish out of order (the suite must put them back in order).
    """
    key = spec.scenario.seed * 7 + len(spec.method)
    time.sleep(0.002 * (key % 5))
    row: dict[str, Any] = {"scenario": spec.scenario.name, "seed": spec.scenario.seed,
                           "method": spec.method, "budget_s": 60.0}
    row.update({k: float(key + i) / 3.0 for i, k in enumerate(INDEXES)})
    row.update({"goal_reached": key % 3 != 0, "collisions": int(key % 4 == 0),
                "final_error_m": 0.05, "outcome": "goal" if key % 3 else "stalled", "ideal": None})
    return row
