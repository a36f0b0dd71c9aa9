"""What the Foxglove view costs the control loop: the time the loop thread spends handing one
cycle (state + cycle record + command) to ``FoxgloveView`` with the WebSocket server up and an
MCAP recording open, and, off the loop thread, the worker's time to turn that cycle into
Foxglove messages. Target: the loop's share below 100 µs per cycle."""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion_runtime.records import CommandSample, ControllerOutput, CycleRecord, StateSample
from p2dx_benchmarks.stats import percentile, summarize
from p2dx_bridge.params import params_for

__all__ = ["FoxgloveBenchOptions", "run_foxglove_bench"]


@dataclass(frozen=True, slots=True)
class FoxgloveBenchOptions:
    """Rounds, cycles per round, cycles handed over between two drains of the worker."""

    rounds: int = 5
    cycles: int = 1000
    burst: int = 20


def _records(i: int) -> tuple[StateSample, CycleRecord, CommandSample]:
    t = 0.1 * i
    x, y, th = 300.0 * t, 200.0 * math.sin(t), 0.1 * math.sin(t)
    sonar = tuple(800.0 + 40.0 * ((i + k) % 17) if k % 5 else math.inf for k in range(16))
    state = StateSample(t, x, y, th, 300.0, 5.0, 295.0, 305.0, 12.8, False, False, True, sonar)
    ctls = tuple(ControllerOutput(name, 250.0 + k, 3.0 - k, 0.2 * k, True, 1.0 + k,
                                  math.inf if k == 3 else 2.0 + k, k != 3)
                 for k, name in enumerate(("corridor", "goal", "avoid", "wall")))
    cycle = CycleRecord(i, t, x, y, th, 12000.0, 5000.0, 800.0, 900.0, 1000.0, (0.1, 0.6, 0.2, 0.1),
                        ctls, 290.0, 4.0, 0.5, 2, False, ("wall",), 0.0008, False)
    return state, cycle, CommandSample(t, i, 290, 4)


def _wait_logged(view: Any, target: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while view.logged + view.dropped < target and time.monotonic() < deadline:
        time.sleep(0.0002)


def run_foxglove_bench(opts: FoxgloveBenchOptions | None = None) -> dict[str, Any]:
    """Loop-side µs per cycle (median, p99 over all cycles) and worker µs per cycle (per round)."""
    from fusion_runtime.telemetry.foxglove import FoxgloveView, SceneSpec, sdk_available

    opts = opts or FoxgloveBenchOptions()
    if not sdk_available():
        return {"error": "foxglove-sdk not installed (the viz extra)"}
    poses = [(p.x_mm, p.y_mm, p.th_deg) for p in params_for("p2dx").sonar_poses]
    records = [_records(i) for i in range(opts.cycles)]
    loop_us: list[float] = []
    worker_us: list[float] = []
    dropped = 0
    with tempfile.TemporaryDirectory(prefix="p2dx-fg-bench-") as tmp:
        for rnd in range(opts.rounds):
            view = FoxgloveView("p2dx", live=("127.0.0.1", 0), record=Path(tmp) / f"r{rnd}.mcap",
                                scene=SceneSpec(walls=[(0, 0, 10000, 0), (0, 0, 0, 10000)]),
                                sonar_poses=poses, truth=lambda: (1000.0, 500.0, 0.2))
            sink = view.json_sink()
            _wait_logged(view, 1)  # the map
            base = view.logged + view.dropped
            # loop side: hand over in bursts, let the worker drain between bursts
            for start in range(0, opts.cycles, opts.burst):
                for state, cycle, command in records[start:start + opts.burst]:
                    t0 = time.perf_counter_ns()
                    view.on_state(state)
                    view.on_cycle(cycle)
                    view.on_command(command)
                    loop_us.append((time.perf_counter_ns() - t0) / 1e3)
                base += 3 * len(records[start:start + opts.burst])
                _wait_logged(view, base)
            # worker side: everything handed over at once, time to drain it
            n = min(opts.cycles, 150)  # stays below the queue bound (3 records per cycle)
            w0 = time.perf_counter()
            for state, cycle, command in records[:n]:
                view.on_state(state)
                view.on_cycle(cycle)
                view.on_command(command)
                sink.write("p2dx/p2dx/state", b'{"t": 0}', state.t)
            _wait_logged(view, base + 3 * n)
            worker_us.append((time.perf_counter() - w0) / n * 1e6)
            dropped += view.dropped
            view.close()
    fig = summarize(loop_us, "us")
    return {
        "loop_us": fig.as_dict(),
        "loop_p50_us": percentile(loop_us, 50.0),
        "loop_p99_us": percentile(loop_us, 99.0),
        "worker_us": summarize(worker_us, "us").as_dict(),
        "cycles": len(loop_us),
        "dropped": dropped,
        "target_loop_us": 100.0,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run_foxglove_bench(), indent=2))
