"""The loop as users run it: `run_mission` with the run folder, Zenoh telemetry and an MCAP
recording all on, against the emulator on a real pty in real time (10 Hz).

Two figures, both from the same run:
- SIP in -> command out as the emulator sees it (last SIP byte written -> first VEL/RVEL
  byte read), the latency the robot feels;
- the loop's own compute time per cycle (SIP decoded -> command written), p50 and p99.
The emulator runs in this process; the mission in a spawned process, as `p2dx run` would.
After the mission, the machine's floor (p2dx_benchmarks/machine_floor.py): a fixed 30 µs piece of
work timed back to back and once per 100 ms, so that the loop's tail can be read against what
the machine gives any paced work.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import socket
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p2dx_benchmarks.latency_bench import TimedServer, latency_summary
from p2dx_benchmarks.machine_floor import machine_floor
from p2dx_benchmarks.stats import percentile
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions

__all__ = ["LoopBenchOptions", "run_loop_bench", "mission_client"]


@dataclass(frozen=True, slots=True)
class LoopBenchOptions:
    """Measured mission length (robot seconds at 10 Hz) and the world."""

    seconds: float = 30.0
    floor_samples: int = 300  # paced samples of the machine-floor work after the mission
    world: str = "office"
    goal_mm: tuple[float, float] = (12000.0, 5000.0)
    connect_timeout_s: float = 20.0
    # a map mission on the world's map with sonar localization on (`p2dx bench --only
    # localization`), the emulator's odometry biased and its sonar noisy so that every
    # update has work to do
    localize: bool = False


#: the emulator's odometry and sonar in the localization variant (p2dx sim's options)
LOCALIZE_EMULATOR = {"odometry_bias": (1.01, 0.99, 1.02), "odometry_error": 0.01,
                     "sonar_noise_mm": 20.0, "seed": 1}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mission_client(port: str, seconds: float, goal_mm: tuple[float, float], out_dir: str,
                   zenoh_port: int, results: Any, localize_on: str | None = None) -> None:
    """Run the whole mission (folder + telemetry + recording) for ``seconds``; report timings.
    ``localize_on``: a map (world name or file) to run the mission on, localized, from the
    odometry origin (0, 0, 0)."""
    from fusion_runtime.config import Config
    from fusion_runtime.localization import localizer_factory
    from fusion_runtime.map_mission import plan_map_mission
    from fusion_runtime.mission import MissionOptions, run_mission

    cfg = Config()
    cfg = cfg.model_copy(update={
        "loop": cfg.loop.model_copy(update={"max_duration_s": seconds}),
        "telemetry": cfg.telemetry.model_copy(update={
            "enabled": True, "listen": (f"tcp/127.0.0.1:{zenoh_port}",)}),
    })
    out = Path(out_dir)
    opts = MissionOptions(port=port, goal_mm=goal_mm, cfg=cfg, out_dir=out / "run",
                          record=out / "run.mcap")
    if localize_on is not None:
        mission = plan_map_mission(localize_on, f"{goal_mm[0] / 1000:g},{goal_mm[1] / 1000:g}",
                                   "0,0,0", cfg)
        opts.route = mission.follower(cfg)
        opts.map_world = mission.world  # as `p2dx run --map`: the sonar grid from the map
        opts.origin = mission.start
        opts.run_info = mission.run_info(cfg)
        opts.make_localizer = localizer_factory(mission.world, cfg.localization, mission.start)
    outcome = run_mission(opts)
    results.put({"compute_us": outcome.result.compute_us, "outcome": outcome.result.outcome,
                 "cycles": outcome.result.cycles, "telemetry_dropped": outcome.telemetry_dropped,
                 "localization": outcome.metrics.get("localization")})


def run_loop_bench(opts: LoopBenchOptions) -> dict[str, Any]:
    """Emulator here (real time), the full mission in a spawned process; figures in ms and µs.

    Raises RuntimeError when the mission never commanded the robot or reported nothing.
    """
    extra: dict[str, Any] = dict(LOCALIZE_EMULATOR) if opts.localize else {}
    server = TimedServer(Emulator(EmulatorSettings(world=opts.world, **extra)), ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    with tempfile.TemporaryDirectory(prefix="p2dx-loop-bench-") as tmp:
        proc = ctx.Process(target=mission_client,
                           args=(server.pty_path, opts.seconds, opts.goal_mm, tmp, _free_port(),
                                 results, opts.world if opts.localize else None))
        proc.start()
        try:
            try:
                report = results.get(timeout=opts.seconds * 3 + opts.connect_timeout_s)
            except queue.Empty:
                raise RuntimeError("loop bench: the mission reported nothing") from None
            log = server.snapshot()
        finally:
            proc.join(10)
            if proc.is_alive():
                proc.terminate()
                proc.join(5)
            server.stop()
            th.join(5)
            server.close()
    if not log.first_command_ns:
        raise RuntimeError("loop bench: the mission sent no command")
    out = latency_summary(log)
    compute = report["compute_us"]
    out.update({
        "compute_p50_us": percentile(compute, 50.0),
        "compute_p99_us": percentile(compute, 99.0),
        "cycles": report["cycles"],
        "outcome": report["outcome"],
        "telemetry_dropped": report["telemetry_dropped"],
        "listeners": "run folder + Zenoh telemetry + MCAP recording"
                     + (" + sonar localization on the map" if opts.localize else ""),
        "localization": report.get("localization"),
        "targets": {"compute_p99_us": 500.0, "p99_ms": 2.0},
        "floor": machine_floor(opts.floor_samples),
    })
    return out
