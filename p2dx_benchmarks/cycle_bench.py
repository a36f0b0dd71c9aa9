"""One full control cycle (``FusionCore.step``) on realistic varying sonar
ranges (a robot driving along a 2 m corridor with an obstacle); p50/p99 in microseconds."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fusion_runtime.config import Config
from fusion_runtime.fusion.core import FusionCore
from p2dx_benchmarks.stats import percentile, summarize
from p2dx_bridge.params import SonarPose, params_for

__all__ = ["CycleBenchOptions", "CycleInput", "corridor_inputs", "run_cycle_bench"]


@dataclass(frozen=True, slots=True)
class CycleBenchOptions:
    """Rounds, cycles per round, corridor half-width (mm), sonar range limit (mm)."""

    rounds: int = 10
    cycles: int = 2000
    half_width_mm: float = 1000.0
    max_range_mm: float = 5000.0
    noise_mm: float = 15.0
    seed: int = 11
    paced_cycles: int = 100  # cycles run at the robot's period after the back-to-back rounds
    period_s: float = 0.1  # the SIP cycle (s) the paced cycles wait between steps


@dataclass(frozen=True, slots=True)
class CycleInput:
    """Decoded state for one cycle: time s, pose mm/rad, speeds mm/s and deg/s, ranges mm."""

    t: float
    x_mm: float
    y_mm: float
    th_rad: float
    v_mm_s: float
    w_deg_s: float
    ranges_mm: tuple[float, ...]


def _ray_to_walls(px: float, py: float, ang: float, half: float, obstacle: tuple[float, float],
                  limit: float) -> float:
    """Range (mm) along ``ang`` from (px, py) to the walls y = +-half or a round obstacle."""
    c, s = math.cos(ang), math.sin(ang)
    best = limit
    if s > 1e-9:
        best = min(best, (half - py) / s)
    elif s < -1e-9:
        best = min(best, (-half - py) / s)
    ox, oy = obstacle
    radius = 250.0
    dx, dy = ox - px, oy - py
    along = dx * c + dy * s
    perp2 = dx * dx + dy * dy - along * along
    if along > 0 and perp2 < radius * radius:
        best = min(best, along - math.sqrt(radius * radius - perp2))
    return best


def corridor_inputs(n: int, opts: CycleBenchOptions,
                    poses: Sequence[SonarPose] | None = None) -> list[CycleInput]:
    """``n`` cycles (100 ms apart) of a robot weaving down a corridor; ranges ray-cast with
    noise, ``inf`` beyond ``max_range_mm``, and about a third of discs stale (``nan``)."""
    poses = poses or params_for("p2dx").sonar_poses
    rng = random.Random(opts.seed)
    out: list[CycleInput] = []
    x = 0.0
    for k in range(n):
        t = 0.1 * k
        y = 350.0 * math.sin(t / 3.0)
        th = 0.35 * math.cos(t / 3.0)
        x += 30.0
        obstacle = (float((int(x) // 4000 + 1) * 4000), 300.0 * math.sin(x / 4000.0))
        ranges: list[float] = []
        for i, p in enumerate(poses):
            if (i + k) % 3 == 0:
                ranges.append(math.nan)
                continue
            sx = x + p.x_mm * math.cos(th) - p.y_mm * math.sin(th)
            sy = y + p.x_mm * math.sin(th) + p.y_mm * math.cos(th)
            r = _ray_to_walls(sx, sy, th + math.radians(p.th_deg), opts.half_width_mm,
                              obstacle, opts.max_range_mm)
            r += rng.gauss(0.0, opts.noise_mm)
            ranges.append(math.inf if r >= opts.max_range_mm else max(r, 100.0))
        out.append(CycleInput(t, x, y, th, 300.0, math.degrees(-0.35 / 3.0 * math.sin(t / 3.0)),
                              tuple(ranges)))
    return out


def run_cycle_bench(opts: CycleBenchOptions, cfg: Config | None = None) -> dict[str, Any]:
    """Time every ``FusionCore.step`` (perf_counter_ns); per-round p50/p99 summarised, µs."""
    cfg = cfg or Config()
    inputs = corridor_inputs(opts.cycles, opts)
    poses = params_for("p2dx").sonar_poses
    p50s: list[float] = []
    p99s: list[float] = []
    maxes: list[float] = []
    for _ in range(opts.rounds):
        core = FusionCore(cfg, poses)
        core.set_goal((inputs[-1].x_mm + 2000.0, 0.0))
        samples: list[float] = []
        clock = time.perf_counter_ns
        for c in inputs:
            t0 = clock()
            core.step(c.t, c.x_mm, c.y_mm, c.th_rad, c.v_mm_s, c.w_deg_s, c.ranges_mm)
            samples.append((clock() - t0) / 1000.0)
        p50s.append(percentile(samples, 50.0))
        p99s.append(percentile(samples, 99.0))
        maxes.append(max(samples))
    paced = _paced_samples(opts, cfg, inputs, poses)
    return {
        "p50_us": summarize(p50s, "us").as_dict(),
        "p99_us": summarize(p99s, "us").as_dict(),
        "max_us": summarize(maxes, "us").as_dict(),
        "cycles_per_round": opts.cycles,
        "paced_p50_us": percentile(paced, 50.0),
        "paced_p99_us": percentile(paced, 99.0),
        "paced_cycles": len(paced),
        "targets": {"p99_us": 300.0},
    }


def _paced_samples(opts: CycleBenchOptions, cfg: Config, inputs: Sequence[CycleInput],
                   poses: Sequence[SonarPose]) -> list[float]:
    """The same steps one per ``period_s`` (µs each), as the loop runs them against a robot:
    between two SIPs the caches cool, so a step costs more than back to back."""
    core = FusionCore(cfg, poses)
    core.set_goal((inputs[-1].x_mm + 2000.0, 0.0))
    samples: list[float] = []
    clock = time.perf_counter_ns
    for c in inputs[:opts.paced_cycles]:
        time.sleep(opts.period_s)
        t0 = clock()
        core.step(c.t, c.x_mm, c.y_mm, c.th_rad, c.v_mm_s, c.w_deg_s, c.ranges_mm)
        samples.append((clock() - t0) / 1000.0)
    return samples
