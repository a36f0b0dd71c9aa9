"""One mission of the scenario suite: what it is (:class:`MissionSpec`) and how it runs
(:func:`run_one`, the one function every executor maps).

``run_one`` is the seam between the suite and the way a mission is driven: the batch link
(driver and emulator in one process, the pty's bytes and lockstep rule, simulated time as the
host's clock), so a mission's row depends on nothing but its spec. Its contract: a picklable
``MissionSpec -> dict`` whose dict holds only what the spec determines (no wall times: the
executors time the call themselves).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["Scenario", "MissionSpec", "INDEXES", "BUDGET_FACTOR", "BUDGET_MIN_S", "mission_config",
           "budget_s", "random_office_map", "route_check", "run_one"]

#: Table 3 index -> (label, unit, format) as the tables print them.
INDEXES: dict[str, tuple[str, str, str]] = {
    "safety_mm": ("safety", "mm", ".0f"),
    "average_velocity_mm_s": ("avg velocity", "mm/s", ".0f"),
    "smoothness_deg": ("smoothness", "deg", ".2f"),
    "travelled_distance_m": ("travelled", "m", ".1f"),
    "elapsed_time_s": ("elapsed", "s", ".1f"),
}

#: a mission's robot-time budget: ``max(BUDGET_MIN_S, BUDGET_FACTOR * ideal time)``, the ideal
#: time being the ideal route at v_max. A stuck baseline then costs seconds, not 600 robot-s.
BUDGET_FACTOR = 2.0
BUDGET_MIN_S = 60.0


@dataclass(frozen=True, slots=True)
class Scenario:
    """One world: a bundled world name (``office``) or a random office seed."""

    name: str
    seed: int
    random_office: bool


@dataclass(frozen=True, slots=True)
class MissionSpec:
    """Everything one mission depends on: the world, the fusion method and the emulator's sonar
    (projection ``single`` | ``closest``, noise std in mm). The emulator seed is the scenario's."""

    scenario: Scenario
    method: str
    sonar_model: str = "single"
    sonar_noise_mm: float = 0.0


def mission_config(method: str, max_duration_s: float) -> Any:
    """The default configuration with telemetry off, ``method`` fusing, and a robot-time
    budget of ``max_duration_s`` (s)."""
    from fusion_runtime.config import Config

    base = Config()
    return base.model_copy(update={
        "telemetry": base.telemetry.model_copy(update={"enabled": False}),
        "fusion": base.fusion.model_copy(update={"method": method}),
        "loop": base.loop.model_copy(update={"max_duration_s": max_duration_s}),
    })


def budget_s(world: str) -> float:
    """Robot-time budget (s) for the world's own start and goal."""
    from fusion_runtime.config import Config
    from fusion_runtime.experiments.office import route_for
    from p2dx_maps.worlds import load_world

    w = load_world(world)
    if w.goal is None:
        raise ValueError(f"world {w.name} has no goal")
    route = route_for(w, w.start[:2], w.goal)
    return max(BUDGET_MIN_S, BUDGET_FACTOR * route.length_mm / Config().metrics.v_max_mm_s)


@lru_cache(maxsize=16)
def random_office_map(seed: int) -> str:
    """``random_office(seed)`` as .map text, built once per worker process: every fusion method
    runs the same office, and building one (with its routability check) costs about as much as
    a tenth of a mission."""
    from p2dx_maps.map_format import dump_map
    from p2dx_maps.world_gen import random_office

    return dump_map(random_office(seed))


def route_check(world: str) -> tuple[bool, float]:
    """Whether the world (a bundled name or a .map path) is solvable, BARN style: a route
    exists on its ground-truth map, boxes included, for a disc of the robot's half-width
    (``route.robot_radius_mm``); and the least gap (mm) that route leaves the disc, nan
    without one."""
    from fusion_runtime.config import Config
    from p2dx_maps.route import NoRouteError, ideal_route
    from p2dx_maps.worlds import load_world

    w = load_world(world)
    if w.goal is None:
        return False, math.nan
    try:
        route = ideal_route(w, w.start[:2], w.goal, Config().route.robot_radius_mm,
                            include_obstacles=True)
    except NoRouteError:
        return False, math.nan
    return True, route.min_clearance_mm


@lru_cache(maxsize=16)
def _scenario_check(scenario: Scenario) -> tuple[bool, float]:
    """:func:`route_check` of a scenario's world, once per worker: every method runs it."""
    if not scenario.random_office:
        return route_check(scenario.name)
    with tempfile.TemporaryDirectory(prefix="p2dx-suite-check-") as tmp:
        path = Path(tmp) / f"{scenario.name}.map"
        path.write_text(random_office_map(scenario.seed), encoding="utf-8")
        return route_check(str(path))


def run_one(spec: MissionSpec) -> dict[str, Any]:
    """Run one mission through the emulator (batch link, in memory) and return its row: scenario,
    seed, method, budget (robot-s), the Table 3 indexes, goal/collisions/outcome, or ``error``
    if it could not run. Every value is determined by ``spec``."""
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission

    scenario = spec.scenario
    tmp = Path(tempfile.mkdtemp(prefix="p2dx-suite-"))
    row: dict[str, Any] = {"scenario": scenario.name, "seed": scenario.seed, "method": spec.method}
    try:
        world = scenario.name
        if scenario.random_office:
            map_path = tmp / f"{scenario.name}.map"
            map_path.write_text(random_office_map(scenario.seed), encoding="utf-8")
            world = str(map_path)
        budget = budget_s(world)
        row["budget_s"] = budget
        row["solvable"], row["route_gap_mm"] = _scenario_check(scenario)
        res = run_office_mission(DemoOptions(world=world, goal=None,
                                             cfg=mission_config(spec.method, budget),
                                             out_dir=tmp / "out", quiet=True, seed=scenario.seed,
                                             sonar_model=spec.sonar_model,
                                             sonar_noise_mm=spec.sonar_noise_mm,
                                             link="batch", files=False, truth=False))
        m = res.metrics
        row.update({k: m[k] for k in INDEXES})
        row.update({"goal_reached": bool(m["goal_reached"]), "collisions": int(m["collisions"]),
                    "final_error_m": m["final_error_m"], "outcome": m.get("outcome"),
                    "ideal": m.get("ideal")})
    except Exception as exc:  # one broken mission must not hide the rest of the suite
        # the temporary folder's name is random: keep it out of the row
        row["error"] = f"{type(exc).__name__}: {exc}".replace(str(tmp), "<tmp>")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return row
