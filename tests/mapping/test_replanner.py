"""Routes out of a trap on the sonar grid: the replanner plans round what it has seen and
through the gaps; the loop takes such a route when it makes no progress without a map. The
missions are real ones, through the emulator on the batch link."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fusion_runtime.config import Config
from fusion_runtime.mapping import GridReplanner
from p2dx_bridge.params import params_for
from p2dx_maps.world import World

# a wall across x = 3000 from y = -3000 to 3000, with a door at y = 1500..2500
WALL = World("wall", np.array([[3000.0, -3000.0, 3000.0, 1500.0],
                               [3000.0, 2500.0, 3000.0, 3000.0]]), np.zeros((0, 4)))


def _look(rp: GridReplanner, world: World, pose: tuple[float, float, float]) -> None:
    """Every disc of a P3DX at ``pose``, ranged along its axis by the world's caster."""
    p = params_for("p3dx")
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    ranges = np.full(len(p.sonar_poses), math.inf)
    for i, d in enumerate(p.sonar_poses):
        ox, oy = x + c * d.x_mm - s * d.y_mm, y + s * d.x_mm + c * d.y_mm
        a = th + math.radians(d.th_deg)
        ranges[i] = world.cast_ray(ox, oy, math.cos(a), math.sin(a), p.sonar_max_range_mm)[0]
    st = SimpleNamespace(last_sonar_numbers=tuple(range(len(ranges))), ranges_mm=ranges)
    rp.observe(st, x, y, th)


def _replanner() -> GridReplanner:
    p = params_for("p3dx")
    return GridReplanner([(d.x_mm, d.y_mm, d.th_deg) for d in p.sonar_poses], (0.0, 0.0),
                         215.0, 100.0, half_size_mm=10000.0)


def test_a_route_goes_round_the_wall_it_has_seen_and_through_its_door() -> None:
    rp = _replanner()
    assert rp.plan((1000.0, 0.0), (5000.0, 0.0)) is None  # nothing seen: nothing to plan
    for y in range(-1500, 1501, 250):  # drive along the wall's face, looking at it
        _look(rp, WALL, (2000.0, float(y), 0.0))
        _look(rp, WALL, (2000.0, float(y), math.pi / 2.0))
    route = rp.plan((2000.0, 0.0), (5000.0, 0.0))
    assert route is not None and len(route) >= 3
    assert route[0] == (2000.0, 0.0) and route[-1] == (5000.0, 0.0)
    pts = np.array(route)
    crossing = [y0 + (3000.0 - x0) / (x1 - x0) * (y1 - y0)
                for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True)
                if (x0 - 3000.0) * (x1 - 3000.0) < 0]
    assert len(crossing) == 1 and 1500.0 + 215.0 <= crossing[0] <= 2500.0 - 215.0


def test_a_goal_walled_in_on_the_grid_has_no_route() -> None:
    rp = _replanner()
    box = World("box", np.array([[4000.0, -1000.0, 6000.0, -1000.0], [6000.0, -1000.0, 6000.0, 1000.0],
                                 [6000.0, 1000.0, 4000.0, 1000.0], [4000.0, 1000.0, 4000.0, -1000.0]]),
                np.zeros((0, 4)))
    for k in range(16):
        _look(rp, box, (5000.0, 0.0, k * math.pi / 8.0))  # seen from inside: every wall
    assert rp.plan((1000.0, 0.0), (5000.0, 0.0)) is None


def _office_mission(seed: int, replans: int) -> dict[str, object]:
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission
    from p2dx_benchmarks.suite_mission import budget_s, mission_config, random_office_map

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"random_office_{seed}.map"
        path.write_text(random_office_map(seed), encoding="utf-8")
        cfg = mission_config("dif", budget_s(str(path)))
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update={"replans": replans})})
        res = run_office_mission(DemoOptions(world=str(path), goal=None, cfg=cfg,
                                             out_dir=Path(tmp) / "out", quiet=True, seed=seed,
                                             link="batch", files=False, truth=False))
    return dict(res.metrics)


@pytest.mark.timeout(120)
def test_an_office_where_the_controllers_get_stuck_is_finished_on_a_replanned_route() -> None:
    # random office 59: the fused controllers alone stop making progress in a dead end
    stuck = _office_mission(59, replans=0)
    assert stuck["outcome"] == "no_progress"
    done = _office_mission(59, replans=Config().loop.replans)
    assert done["outcome"] == "goal" and done["collisions"] == 0
    assert done["safety"]["replans"] >= 1  # type: ignore[index]
