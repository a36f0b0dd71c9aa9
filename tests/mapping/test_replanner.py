"""Routes out of a trap on the sonar grid: the replanner plans round what it has seen and
through the gaps; the loop takes such a route when it makes no progress without a map. The
missions are real ones, through the emulator on the batch link."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from fusion_runtime.config import Config
from fusion_runtime.mapping import GridReplanner
from p2dx_bridge.params import params_for
from p2dx_maps.world import World, box_segments

# a wall across x = 3000 from y = -3000 to 3000, with a door at y = 1500..2500
WALL = World("wall", np.array([[3000.0, -3000.0, 3000.0, 1500.0],
                               [3000.0, 2500.0, 3000.0, 3000.0]]), np.zeros((0, 4)))


def _look(rp: GridReplanner, world: World, pose: tuple[float, float, float]) -> None:
    """Every disc of a P3DX at ``pose``, ranged along its axis by the world's caster."""
    _look_from(rp, world, pose, pose)


def _replanner() -> GridReplanner:
    p = params_for("p3dx")
    return GridReplanner([(d.x_mm, d.y_mm, d.th_deg) for d in p.sonar_poses], (0.0, 0.0),
                         215.0, 100.0, half_size_mm=10000.0)


def test_a_route_goes_round_the_wall_it_has_seen_and_through_its_door() -> None:
    rp = _replanner()
    # nothing seen yet: the straight line, which nothing blocks
    assert rp.plan((1000.0, 0.0), (5000.0, 0.0)) == [(1000.0, 0.0), (5000.0, 0.0)]
    assert rp.blocking([(1000.0, 0.0), (5000.0, 0.0)]) is None
    for y in range(-1500, 1501, 250):  # drive along the wall's face, looking at it
        _look(rp, WALL, (2000.0, float(y), 0.0))
        _look(rp, WALL, (2000.0, float(y), math.pi / 2.0))
    assert rp.blocking([(1000.0, 0.0), (5000.0, 0.0)]) is not None  # the straight line hits the wall
    route = rp.plan((2000.0, 0.0), (5000.0, 0.0))
    assert route is not None and len(route) >= 3
    assert rp.blocking(route) is None  # and the route round it does not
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


def _office_mission(seed: int, replans: int, **loop: float) -> dict[str, object]:
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission
    from p2dx_benchmarks.suite_mission import budget_s, mission_config, random_office_map

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"random_office_{seed}.map"
        path.write_text(random_office_map(seed), encoding="utf-8")
        cfg = mission_config("dif", budget_s(str(path)))
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update={"replans": replans,
                                                                         **loop})})
        res = run_office_mission(DemoOptions(world=str(path), goal=None, cfg=cfg,
                                             out_dir=Path(tmp) / "out", quiet=True, seed=seed,
                                             link="batch", files=False, truth=False))
    return dict(res.metrics)


def _timeout_without(seed: int, **off: float) -> list[str]:
    """Random office ``seed`` runs out of its time with the ``off`` [loop] settings and
    reaches its goal without a collision with the defaults; the events of that run."""
    replans = Config().loop.replans
    assert _office_mission(seed, replans=replans, **off)["outcome"] == "timeout"
    done = _office_mission(seed, replans=replans)
    assert done["outcome"] == "goal" and done["collisions"] == 0
    return [e["event"] for e in done["safety"]["events"]]  # type: ignore[index]


@pytest.mark.timeout(120)
def test_an_office_where_the_controllers_get_stuck_is_finished_on_a_replanned_route() -> None:
    # random office 59: the fused controllers alone stop making progress in a dead end
    stuck = _office_mission(59, replans=0)
    assert stuck["outcome"] == "no_progress"
    done = _office_mission(59, replans=Config().loop.replans)
    assert done["outcome"] == "goal" and done["collisions"] == 0
    assert done["safety"]["replans"] >= 1  # type: ignore[index]


@pytest.mark.timeout(120)
def test_a_dead_end_is_left_on_a_grid_route_before_the_window_ends() -> None:
    # random office 149: the goal lies south-east, past the end of a corridor; the paper's law
    # steers into a dead end south of it. Waiting for the window's replan runs out the
    # suite's budget (2 x the ideal time); asking the grid after 10 s without progress
    # takes a route back out, and the window is not started again by it.
    events = _timeout_without(149, replan_after_s=0.0)
    assert "rerouted" in events
    assert events.index("rerouted") < (events.index("replanned") if "replanned" in events
                                       else len(events))


@pytest.mark.timeout(120)
def test_the_grid_is_asked_again_while_no_progress_comes() -> None:
    # random office 267: the robot circles in a dead end south of the start; the first early
    # ask's route leads on through cells not seen yet and is not taken. Asked again 10 s
    # later, the grid gives the way back out before the window or a retrace; asked once, the
    # robot waited for the window and ran out of time.
    done = _office_mission(267, replans=Config().loop.replans)
    assert done["outcome"] == "goal" and done["collisions"] == 0
    events = done["safety"]["events"]  # type: ignore[index]
    assert events[0]["event"] == "rerouted"  # type: ignore[index]


@pytest.mark.timeout(120)
def test_without_a_map_a_grid_route_that_runs_into_a_wall_found_since_is_planned_again() -> None:
    # random office 444: the early route out of a dead end, planned through cells not seen
    # yet, runs into a wall the sonar finds on the way; checked once a second it is planned
    # again round that wall, and the goal is reached within the suite's budget. Never
    # checked, the robot follows it to the wall and runs out of time.
    events = _timeout_without(444, replan_check_s=0.0)
    assert events.count("rerouted") >= 2  # the early route, then the one round the wall


# a 9 m x 4 m room, the map of the tests below
ROOM = World("room", np.array([[-1000.0, -2000.0, 8000.0, -2000.0],
                               [8000.0, -2000.0, 8000.0, 2000.0],
                               [8000.0, 2000.0, -1000.0, 2000.0],
                               [-1000.0, 2000.0, -1000.0, -2000.0]]), np.zeros((0, 4)))


def _map_replanner(base: World, **kwargs: Any) -> GridReplanner:
    p = params_for("p3dx")
    return GridReplanner([(d.x_mm, d.y_mm, d.th_deg) for d in p.sonar_poses], (0.0, 0.0),
                         215.0, 100.0, base=base, **kwargs)


def test_with_a_map_only_what_the_map_lacks_is_found_and_routed_round() -> None:
    room = ROOM
    rp = _map_replanner(room, plan_resolution_mm=50.0)
    straight = [(0.0, 0.0), (6000.0, 0.0)]
    assert not rp.found().any() and rp.blocking(straight) is None
    # the building has a box on the straight line that the map does not have
    building = World("room+box", room.walls, box_segments(3500.0, 0.0, 600.0, 600.0))
    for k in range(16):
        _look(rp, building, (1500.0, 0.0, k * math.pi / 8.0))
    found = rp.found()
    assert found.any()
    rows, cols = np.nonzero(found)
    xs = rp.grid.x0 + (cols + 0.5) * rp.grid.resolution_mm
    ys = rp.grid.y0 + (rows + 0.5) * rp.grid.resolution_mm
    # inside the room all of it is near the box: the map's own walls are not found again
    # (the cone's arc on an oblique wall also marks cells behind it, where no route goes)
    inside = (np.abs(ys) < 2000.0) & (xs > -1000.0) & (xs < 8000.0)
    assert inside.any()
    assert np.all(np.abs(xs[inside] - 3500.0) <= 600.0) and np.all(np.abs(ys[inside]) <= 600.0)
    assert rp.blocking(straight) is not None
    route = rp.plan((1500.0, 0.0), (6000.0, 0.0))
    assert route is not None and rp.blocking(route) is None
    assert max(abs(py) for _, py in route) >= 300.0 + 215.0  # round the box, not through it


def test_a_gap_too_narrow_for_the_margin_but_not_for_the_body_still_has_a_route() -> None:
    # a wall across x = 3000 with a 560 mm door: the body (430 mm) fits, body + margin
    # (630 mm) does not
    door = World("door", np.array([[3000.0, -3000.0, 3000.0, -280.0],
                                   [3000.0, 280.0, 3000.0, 3000.0]]), np.zeros((0, 4)))
    rp = _replanner()
    for y in range(-2500, 2501, 250):
        _look(rp, door, (2000.0, float(y), 0.0))
    route = rp.plan((2000.0, -1000.0), (5000.0, 0.0))
    assert route is not None
    no_margin = _replanner()
    no_margin.grid = rp.grid
    no_margin.margin_mm = 10000.0  # no gap anywhere is that wide: only the body's pass counts
    assert no_margin.plan((2000.0, -1000.0), (5000.0, 0.0)) is not None


@pytest.mark.timeout(300)
@pytest.mark.parametrize("seed", [2, 3])
def test_a_map_mission_goes_round_a_box_the_map_lacks_and_calls_a_closed_goal_unreachable(
        seed: int) -> None:
    from p2dx_benchmarks.unmapped import run_case

    box = run_case("box", seed)
    assert box["outcome"] == "goal" and box["collisions"] == 0 and box["replans"] >= 1
    closed = run_case("closed", seed)
    assert closed["outcome"] == "unreachable" and closed["collisions"] == 0


def test_echoes_the_map_explains_find_nothing_in_the_building_the_map_draws() -> None:
    from p2dx_maps.worlds import load_world

    two_rooms = load_world(str(Path(__file__).resolve().parents[1] / "maps" / "data"
                               / "two_rooms.map"))
    rp = _map_replanner(two_rooms, occupied_log_odds=0.5)
    # the robot's way from the Dock through the door to the desk, looking all round
    for x, y in [(1000.0, 1000.0), (2500.0, 1800.0), (3600.0, 2000.0), (4500.0, 2000.0),
                 (5500.0, 2000.0), (7000.0, 2000.0), (7000.0, 3000.0)]:
        for k in range(8):
            _look(rp, two_rooms, (x, y, k * math.pi / 4.0))
    assert rp.grid.readings > 0
    assert not rp.found().any()  # every echo came off a line of the map
    route = rp.plan((1000.0, 1000.0), (7000.0, 3000.0))
    assert route is not None and len(route) >= 2 and rp.blocking(route) is None


def test_forget_drops_what_the_sonar_found_and_keeps_the_map() -> None:
    room = ROOM
    rp = _map_replanner(room)
    prior = rp.grid.log_odds.copy()
    building = World("room+box", room.walls, box_segments(3500.0, 0.0, 600.0, 600.0))
    for k in range(16):
        _look(rp, building, (1500.0, 0.0, k * math.pi / 8.0))
    assert rp.found().any()
    rp.forget()
    assert not rp.found().any()
    assert np.array_equal(rp.grid.log_odds, prior)  # the map's cells are still the map's


def test_a_grid_sample_is_what_the_sonar_has_seen_and_on_a_map_all_of_it() -> None:
    rp = _replanner()
    empty = rp.sample(0.5, "odometry")
    assert (empty.width, empty.height, empty.cells) == (1, 1, b"\xff")  # one unknown cell
    for y in range(-1500, 1501, 500):
        _look(rp, WALL, (2000.0, float(y), 0.0))
    g = rp.sample(3.0, "odometry")
    cells = np.frombuffer(g.cells, dtype=np.int8).reshape(g.height, g.width)
    assert g.t == 3.0 and g.frame == "odometry" and g.resolution_mm == 100.0
    # the box of what was seen: the front discs' cones from x = 2000 to the wall
    assert 2000.0 < g.origin_x_mm <= 2200.0 and g.origin_x_mm + g.width * 100.0 > 3000.0
    assert g.width < 100 and g.height < 100  # not the grid's 20 m square
    row, col = int((0.0 - g.origin_y_mm) // 100), int((3000.0 - g.origin_x_mm) // 100)
    assert cells[row, col] > 65  # the wall, occupied
    assert 0 <= cells[row, col - 5] < 50  # in front of it, more likely free than not
    assert (cells == -1).any() and g.found == int((rp.found()).sum()) > 0
    p = params_for("p3dx")
    on_map = GridReplanner([(d.x_mm, d.y_mm, d.th_deg) for d in p.sonar_poses], (0.0, 0.0),
                           215.0, 100.0, base=WALL)
    m = on_map.sample(0.0, "map")
    grid = on_map.grid
    assert (m.width, m.height) == (grid.ncols, grid.nrows) and m.found == 0
    cells = np.frombuffer(m.cells, dtype=np.int8)
    assert set(np.unique(cells)) == {-1, 98}  # the map's lines at the clamp, the rest unknown


BOX_ROOM = World("room with a box", np.concatenate([
    np.array([[-3000.0, -2000.0, 4000.0, -2000.0], [4000.0, -2000.0, 4000.0, 2500.0],
              [4000.0, 2500.0, -3000.0, 2500.0], [-3000.0, 2500.0, -3000.0, -2000.0]]),
    box_segments(1500.0, 800.0, 600.0, 400.0)]), np.zeros((0, 4)))


def _off(pose: tuple[float, float, float], about: tuple[float, float, float], ex: float,
         ey: float, eth: float) -> tuple[float, float, float]:
    """``pose`` moved by the error (ex, ey mm, eth rad): turned by eth about ``about``'s
    position, then shifted."""
    c, s = math.cos(eth), math.sin(eth)
    rx, ry = pose[0] - about[0], pose[1] - about[1]
    return about[0] + ex + c * rx - s * ry, about[1] + ey + s * rx + c * ry, pose[2] + eth


def test_echoes_held_after_a_reconnect_bring_a_pose_well_off_back_and_leave_a_good_one() -> None:
    rp = _replanner()
    for x in range(-2000, 3001, 500):  # a lap of the room builds its walls into the grid
        for th in (0.0, math.pi / 2.0, math.pi, -math.pi / 2.0):
            _look(rp, BOX_ROOM, (float(x), -500.0, th))
    start = (500.0, -600.0, 0.3)
    path = [(start[0] + k * 30.0 * math.cos(0.3), start[1] + k * 30.0 * math.sin(0.3), 0.3)
            for k in range(10)]  # a second of driving at 300 mm/s after the reconnect
    err = (250.0, -170.0, math.radians(10.0))  # the believed pose 300 mm and 10 degrees off
    rp.hold()
    for true in path:  # each reading ranged from the true pose, placed from the believed one
        _look_from(rp, BOX_ROOM, true, _off(true, start, *err))
    believed = _off(start, start, *err)
    fix = rp.anchor(believed[:2], 600.0, math.radians(25.0))
    assert fix is not None
    dx, dy, dth, gain = fix
    assert gain > 10.0
    assert math.hypot(believed[0] + dx - start[0], believed[1] + dy - start[1]) < 150.0
    assert abs(math.degrees(believed[2] + dth - start[2])) < 3.0
    rp.hold()
    for true in path:
        _look_from(rp, BOX_ROOM, true, true)
    assert rp.anchor(start[:2], 600.0, math.radians(25.0)) is None  # nothing to move


def _look_from(rp: GridReplanner, world: World, true: tuple[float, float, float],
               believed: tuple[float, float, float]) -> None:
    """Every disc ranged from the ``true`` pose, the readings handed over at ``believed``."""
    p = params_for("p3dx")
    x, y, th = true
    c, s = math.cos(th), math.sin(th)
    ranges = np.full(len(p.sonar_poses), math.inf)
    for i, d in enumerate(p.sonar_poses):
        ox, oy = x + c * d.x_mm - s * d.y_mm, y + s * d.x_mm + c * d.y_mm
        a = th + math.radians(d.th_deg)
        ranges[i] = world.cast_ray(ox, oy, math.cos(a), math.sin(a), p.sonar_max_range_mm)[0]
    st = SimpleNamespace(last_sonar_numbers=tuple(range(len(ranges))), ranges_mm=ranges)
    rp.observe(st, *believed)
