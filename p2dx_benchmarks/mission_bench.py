"""Lockstep mission speed — robot-seconds simulated per wall-second for the
office experiment through the real pty: ``run_office_mission`` end to end (telemetry off), and
``run_mission`` alone (connect + loop, no report) as ``loop_speedup``, and the emulator in its
own ``p2dx sim --lockstep`` process as ``two_process_speedup``; and the batch path (driver and
emulator in one thread, no pty, no files: what studies use) as ``batch_speedup``, with
``batch_vs_two_process`` the ratio of the two measured side by side in each repetition."""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion_runtime.config import Config
from p2dx_benchmarks.stats import summarize

__all__ = ["MissionBenchOptions", "run_mission_bench"]


@dataclass(frozen=True, slots=True)
class MissionBenchOptions:
    """World, goal (mm; None = the world's goal), repetitions."""

    world: str = "office"
    goal_mm: tuple[float, float] | None = None
    repeats: int = 3
    max_robot_s: float | None = None  # cap on simulated mission time (config loop.max_duration_s)


def _bench_config(max_robot_s: float | None) -> Config:
    """Defaults with telemetry off and, optionally, a cap on the mission's simulated time (s)."""
    cfg = Config()
    cfg = cfg.model_copy(update={"telemetry": cfg.telemetry.model_copy(update={"enabled": False})})
    if max_robot_s is not None:
        cfg = cfg.model_copy(
            update={"loop": cfg.loop.model_copy(update={"max_duration_s": max_robot_s})}
        )
    return cfg


def _loop_only(world: str, goal_mm: tuple[float, float] | None, cfg: Config,
               out: Path) -> tuple[float, float]:
    """(simulated s, wall s) of ``run_mission`` alone against a lockstep emulator on a pty,
    without the world/route setup and report writing that ``run_office_mission`` adds."""
    import math
    import threading

    from fusion_runtime.mission import MissionOptions, run_mission
    from p2dx_maps.worlds import load_world
    from sim_device.emulator import Emulator, EmulatorSettings
    from sim_device.serve import ServeOptions, Server

    w = load_world(world)
    goal = goal_mm if goal_mm is not None else w.goal
    if goal is None:
        raise ValueError(f"world {world} has no goal")
    x, y, th = w.start
    server = Server(Emulator(EmulatorSettings(world=world, pose=(x, y, math.degrees(th)))),
                    ServeOptions(lockstep=True, lockstep_timeout_s=0.5))
    thread = threading.Thread(target=server.run, name="emulator", daemon=True)
    thread.start()
    try:
        t0 = time.perf_counter()
        run_mission(MissionOptions(port=server.pty_path or "", goal_mm=goal, cfg=cfg,
                                   out_dir=out, origin=w.start))
        wall = time.perf_counter() - t0
    finally:
        server.stop()
        thread.join(5)
        server.close()
    # the emulator's own clock since OPEN: robot seconds, whatever the host counted
    return float(server.emu.session_t), wall


def _two_processes(world: str, goal_mm: tuple[float, float] | None, cfg: Config,
                   tmp: Path) -> tuple[float, float]:
    """(simulated s, wall s) with the emulator as its own `p2dx sim --lockstep` process and
    the runtime in this one, the way a user runs them: both cores, no shared GIL."""
    import os
    import subprocess
    import sys

    from fusion_runtime.mission import MissionOptions, run_mission
    from p2dx_maps.worlds import load_world

    w = load_world(world)
    goal = goal_mm if goal_mm is not None else w.goal
    if goal is None:
        raise ValueError(f"world {world} has no goal")
    link = str(tmp / "robot")
    truth = tmp / "truth.jsonl"
    sim = subprocess.Popen([sys.executable, "-m", "fusion_runtime.cli", "sim", "--world", world,
                            "--lockstep", "--lockstep-timeout", "0.5", "--link", link,
                            "--truth", str(truth)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20.0
        while not os.path.exists(link) and time.monotonic() < deadline:
            time.sleep(0.02)
        t0 = time.perf_counter()
        run_mission(MissionOptions(port=link, goal_mm=goal, cfg=cfg,
                                   origin=w.start))
        wall = time.perf_counter() - t0
    finally:
        sim.terminate()
        sim.wait(10)
    # robot seconds from the emulator's ground truth: one row per SIP cycle, simulated time
    rows = [json.loads(line) for line in truth.read_text(encoding="utf-8").splitlines() if line]
    robot_s = float(rows[-1]["t"]) - float(rows[0]["t"]) if len(rows) > 1 else 0.0
    return robot_s, wall


def _batch(world: str, goal_mm: tuple[float, float] | None, cfg: Config) -> tuple[float, float, bool]:
    """(simulated s, wall s, goal reached) of the office mission on the batch link, in memory,
    as the suite runs it: telemetry off (no Zenoh session per mission) and no truth rows
    (collisions come from the emulator itself)."""
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission

    cfg = cfg.model_copy(update={"telemetry": cfg.telemetry.model_copy(update={"enabled": False})})
    t0 = time.perf_counter()
    res = run_office_mission(DemoOptions(world=world, goal=goal_mm, cfg=cfg, quiet=True,
                                         link="batch", files=False, truth=False))
    wall = time.perf_counter() - t0
    sim = float(res.emulator.session_t) if res.emulator is not None else 0.0
    return sim, wall, bool(res.metrics.get("goal_reached"))


def run_mission_bench(opts: MissionBenchOptions) -> dict[str, Any]:
    """Run the mission ``repeats`` times; speed-up = simulated s / wall s per run."""
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission

    speedups: list[float] = []
    robot_s: list[float] = []
    wall_s: list[float] = []
    reached: list[bool] = []
    loop_speedups: list[float] = []
    two_speedups: list[float] = []
    batch_speedups: list[float] = []
    batch_walls: list[float] = []
    ratios: list[float] = []
    cfg = _bench_config(opts.max_robot_s)
    _batch(opts.world, opts.goal_mm, cfg)  # imports and first-call costs out of the figures
    for _ in range(opts.repeats):
        with tempfile.TemporaryDirectory(prefix="p2dx-bench-") as tmp:
            t0 = time.perf_counter()
            res = run_office_mission(
                DemoOptions(world=opts.world, goal=opts.goal_mm, cfg=cfg, out_dir=Path(tmp),
                            quiet=True),
            )
            wall = time.perf_counter() - t0
        sim = float(res.emulator.session_t) if res.emulator is not None else 0.0
        robot_s.append(sim)
        wall_s.append(wall)
        speedups.append(sim / wall if wall > 0 else 0.0)
        reached.append(bool(res.metrics.get("goal_reached")))
        with tempfile.TemporaryDirectory(prefix="p2dx-bench-") as tmp:
            sim_l, wall_l = _loop_only(opts.world, opts.goal_mm, cfg, Path(tmp))
        loop_speedups.append(sim_l / wall_l if wall_l > 0 else 0.0)
        with tempfile.TemporaryDirectory(prefix="p2dx-bench-") as tmp:
            sim_p, wall_p = _two_processes(opts.world, opts.goal_mm, cfg, Path(tmp))
        two_speedups.append(sim_p / wall_p if wall_p > 0 else 0.0)
        sim_b, wall_b, ok_b = _batch(opts.world, opts.goal_mm, cfg)
        reached.append(ok_b)
        batch_walls.append(wall_b)
        batch_speedups.append(sim_b / wall_b if wall_b > 0 else 0.0)
        ratios.append(batch_speedups[-1] / two_speedups[-1] if two_speedups[-1] > 0 else 0.0)
    return {
        "speedup": summarize(speedups, "x real time").as_dict(),
        "loop_speedup": summarize(loop_speedups, "x real time").as_dict(),
        "two_process_speedup": summarize(two_speedups, "x real time").as_dict(),
        "batch_speedup": summarize(batch_speedups, "x real time").as_dict(),
        "batch_missions_per_core_s": summarize([1.0 / w for w in batch_walls if w > 0],
                                               "missions/core-s").as_dict(),
        "batch_vs_two_process": summarize(ratios, "x").as_dict(),
        "robot_s": summarize(robot_s, "s").as_dict(),
        "wall_s": summarize(wall_s, "s").as_dict(),
        "world": opts.world,
        "goal_reached": all(reached),
        "targets": {"speedup": 100.0, "batch_speedup": 500.0},
    }
