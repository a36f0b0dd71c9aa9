"""The global route of a map mission: ``RoutePlanner`` construction (rasterise the map,
distance transform, cell graph: once per map) and one ``plan`` per named goal from the map's
start. Times are seconds of wall time. The map is ``map_path``, else AMRISim's AMROffice.map
when ``$AMRISIM`` points at an AMRISim build, else the built-in office."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion_runtime.config import RouteConfig
from p2dx_benchmarks.stats import summarize
from p2dx_maps.route import NoRouteError, RoutePlanner
from p2dx_maps.world import World
from p2dx_maps.worlds import load_world

__all__ = ["RouteBenchOptions", "bench_map", "run_route_bench"]


@dataclass(frozen=True, slots=True)
class RouteBenchOptions:
    """Which map, and how many constructions (each followed by a plan to every goal)."""

    map_path: str | None = None
    repeats: int = 7


def bench_map(opts: RouteBenchOptions) -> str:
    """The map the benchmark plans on (a path or a built-in world name)."""
    if opts.map_path is not None:
        return opts.map_path
    amrisim = os.environ.get("AMRISIM")
    if amrisim and (Path(amrisim) / "AMROffice.map").is_file():
        return str(Path(amrisim) / "AMROffice.map")
    return "office"


def _goals(world: World) -> list[tuple[float, float]]:
    goals = [(p.x_mm, p.y_mm) for p in world.places if p.kind != "RobotHome"
             and (p.x_mm, p.y_mm) != world.start[:2]]
    if not goals and world.goal is not None:
        goals = [world.goal]
    return goals


def run_route_bench(opts: RouteBenchOptions) -> dict[str, Any]:
    """build_s and plan_s summaries, with the map's name, segment count and grid size."""
    world = load_world(bench_map(opts))
    rc = RouteConfig()
    goals = _goals(world)
    build, plan = [], []
    routes = unreachable = 0
    cells = 0
    for _ in range(opts.repeats):
        t0 = time.perf_counter()
        planner = RoutePlanner(world, rc.robot_radius_mm, rc.margin_mm, comfort_mm=rc.comfort_mm,
                               resolution_mm=rc.resolution_mm)
        build.append(time.perf_counter() - t0)
        cells = planner.cells
        for goal in goals:
            t0 = time.perf_counter()
            try:
                planner.plan(world.start[:2], goal)
                routes += 1
            except NoRouteError:
                unreachable += 1
            plan.append(time.perf_counter() - t0)
    return {
        "map": world.name,
        "segments": int(len(world.segments)),
        "grid_cells": cells,
        "goals": len(goals),
        "routes": routes // max(1, opts.repeats),
        "unreachable": unreachable // max(1, opts.repeats),
        "build_s": summarize(build, "s").as_dict(),
        "plan_s": summarize(plan, "s").as_dict() if plan else None,
    }
