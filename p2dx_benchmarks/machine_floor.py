"""What this machine gives any paced Python work: the floor under the whole-loop figures.

A fixed piece of work (a few hundred bytecodes and ten small numpy operations, about 30 µs on
a warm core) is timed back to back and then once per SIP period after a sleep, the way the
control loop runs it. The ratio between the two is what a cycle pays for running cold (caches
and TLBs refilled, a virtual CPU woken) before any of its own code counts; a loop whose p99 is
asked to stay under a bound cannot do better than this work's p99 plus its own cost.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from p2dx_benchmarks.stats import percentile

__all__ = ["fixed_work", "machine_floor"]


def fixed_work() -> float:
    """The fixed piece of work (its result only keeps it from being optimised away)."""
    a = np.arange(64.0)
    s = 0.0
    for i in range(300):
        s += i * 0.5
    for _ in range(10):
        a = np.sqrt(a + 1.0)
    return s + float(a.sum())


def machine_floor(samples: int = 300, period_s: float = 0.1) -> dict[str, Any]:
    """p50 / p99 (µs) of :func:`fixed_work` back to back and once per ``period_s`` (s)."""
    for _ in range(2000):
        fixed_work()
    warm: list[float] = []
    for _ in range(2000):
        t0 = time.perf_counter()
        fixed_work()
        warm.append((time.perf_counter() - t0) * 1e6)
    paced: list[float] = []
    for _ in range(samples):
        time.sleep(period_s)
        t0 = time.perf_counter()
        fixed_work()
        paced.append((time.perf_counter() - t0) * 1e6)
    return {"warm_p50_us": percentile(warm, 50.0), "warm_p99_us": percentile(warm, 99.0),
            "paced_p50_us": percentile(paced, 50.0), "paced_p99_us": percentile(paced, 99.0),
            "paced_samples": samples, "period_s": period_s}
