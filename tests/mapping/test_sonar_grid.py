"""The sonar occupancy grid: a reading frees its cone up to the echo and marks the arc at
the echo; without an echo it says nothing; a map's solids start occupied; a box the map does
not have is learnt from readings. Ranges come from the world's own ray caster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.mapping import SonarGrid
from p2dx_bridge.params import params_for
from p2dx_maps.world import World, box_segments

ROOM = World("room", box_segments(3000.0, 2000.0, 6000.0, 4000.0), np.zeros((0, 4)))
BOX = box_segments(4500.0, 2000.0, 400.0, 400.0)
ROOM_WITH_BOX = World("room+box", ROOM.walls, BOX)


def _scan(world: World, grid: SonarGrid, pose: tuple[float, float, float]) -> None:
    """Every disc of a P3DX's ring at ``pose`` (mm, mm, rad), ranged as a sonar ranges: the
    nearest surface anywhere in its 15 deg beam (seven rays across it)."""
    x, y, th = pose
    p = params_for("p3dx")
    c, s = math.cos(th), math.sin(th)
    for disc in p.sonar_poses:
        dx = x + c * disc.x_mm - s * disc.y_mm
        dy = y + s * disc.x_mm + c * disc.y_mm
        axis = th + math.radians(disc.th_deg)
        r = min(world.cast_ray(dx, dy, math.cos(axis + a), math.sin(axis + a),
                               p.sonar_max_range_mm)[0]
                for a in np.radians(np.linspace(-7.5, 7.5, 7)).tolist())
        grid.integrate(dx, dy, axis, r)


def _value(grid: SonarGrid, x: float, y: float) -> float:
    cell = grid.cell_of(x, y)
    assert cell is not None
    return float(grid.log_odds[cell])


def test_a_reading_frees_its_cone_and_marks_the_arc_at_the_echo() -> None:
    grid = SonarGrid((0.0, 0.0, 6000.0, 4000.0))
    for _ in range(5):
        grid.integrate(1000.0, 2000.0, 0.0, 2000.0)  # a wall 2 m ahead, along +x
    assert _value(grid, 2950.0, 2000.0) > 2.0  # the arc: occupied
    assert _value(grid, 2950.0, 2150.0) > 0.0  # still inside the 15 deg cone at 2 m
    assert _value(grid, 2000.0, 2000.0) < -1.0  # before the echo: free
    assert _value(grid, 3500.0, 2000.0) == 0.0  # behind the echo: unknown
    assert _value(grid, 2000.0, 2600.0) == 0.0  # outside the cone: unknown
    assert _value(grid, 500.0, 2000.0) == 0.0  # behind the disc
    assert float(grid.log_odds.max()) <= grid.clamp and float(grid.log_odds.min()) >= -grid.clamp


def test_no_echo_says_nothing_unless_asked_to_free_some_range() -> None:
    grid = SonarGrid((0.0, 0.0, 6000.0, 4000.0))
    grid.integrate(1000.0, 2000.0, 0.0, math.inf)
    assert not grid.log_odds.any()
    sure = SonarGrid((0.0, 0.0, 6000.0, 4000.0), no_echo_free_mm=1000.0)
    sure.integrate(1000.0, 2000.0, 0.0, math.inf)
    assert _value(sure, 1500.0, 2000.0) < 0.0 and _value(sure, 2500.0, 2000.0) == 0.0


def test_driving_through_the_room_finds_its_walls_and_the_space_inside() -> None:
    grid = SonarGrid((-500.0, -500.0, 6500.0, 4500.0))
    for x in range(1000, 5001, 250):  # along the room's axis, then back the other way
        _scan(ROOM, grid, (float(x), 2000.0, 0.0))
        _scan(ROOM, grid, (float(x), 2000.0, math.pi))
    occupied = grid.occupied(1.0)
    rows, cols = np.nonzero(occupied)
    xs = grid.x0 + (cols + 0.5) * grid.resolution_mm
    ys = grid.y0 + (rows + 0.5) * grid.resolution_mm
    # every occupied cell lies on a wall, to within a cell and a half, except in the room's
    # corners: there a cone hears both walls at one range, and a robot on the room's axis
    # never looks at those cells from an angle that frees them (sonar's corner arcs)
    near_wall = np.minimum.reduce([np.abs(xs), np.abs(xs - 6000.0), np.abs(ys),
                                   np.abs(ys - 4000.0)])
    in_corner = (np.minimum(xs, 6000.0 - xs) < 700.0) & (np.minimum(ys, 4000.0 - ys) < 700.0)
    assert len(xs) > 100 and float(near_wall[~in_corner].max()) <= 150.0
    # the walls themselves: most of their cells occupied
    wall_cells = near_wall <= 150.0
    assert int(wall_cells.sum()) >= 0.8 * 2 * (60 + 40)
    assert _value(grid, 3000.0, 2000.0) < 0.0 and _value(grid, 1500.0, 2000.0) < 0.0


def test_from_the_map_its_solids_start_occupied_and_an_unmapped_box_is_learnt() -> None:
    grid = SonarGrid.for_world(ROOM, margin_mm=500.0)
    assert _value(grid, 0.0, 2000.0) == grid.clamp  # the west wall, from the map
    assert _value(grid, 4300.0, 2000.0) == 0.0  # the box's face: not in the map
    for k in range(8):
        _scan(ROOM_WITH_BOX, grid, (2500.0, 2000.0, k * math.pi / 4.0))
    assert _value(grid, 4300.0, 2000.0) > 0.0  # the face the robot sees, learnt
    assert _value(grid, 3500.0, 2000.0) < 0.0  # the space before it, free
    assert _value(grid, 0.0, 2000.0) == grid.clamp  # the map's wall stays


@pytest.mark.parametrize("kwargs, says", [
    ({"bounds_mm": (0.0, 0.0, 0.0, 10.0)}, "enclose no area"),
    ({"resolution_mm": 0.0}, "resolution_mm must be positive"),
    ({"cone_deg": -1.0}, "cone_deg must be positive"),
    ({"no_echo_free_mm": -1.0}, "no_echo_free_mm must be >= 0"),
])
def test_bad_sizes_are_named(kwargs: dict[str, object], says: str) -> None:
    args: dict[str, object] = {"bounds_mm": (0.0, 0.0, 1000.0, 1000.0)} | kwargs
    with pytest.raises(ValueError, match=says):
        SonarGrid(**args)  # type: ignore[arg-type]


def _reference(grid: SonarGrid, x: float, y: float, axis: float, r: float) -> np.ndarray:
    """The cone rule over every cell of the grid, without any window: the change one
    reading makes to the log odds (no clamp)."""
    res = grid.resolution_mm
    cx = grid.x0 + (np.arange(grid.ncols) + 0.5) * res - x
    cy = grid.y0 + (np.arange(grid.nrows) + 0.5) * res - y
    dx, dy = np.meshgrid(cx, cy)
    along = dx * math.cos(axis) + dy * math.sin(axis)
    across = np.abs(-dx * math.sin(axis) + dy * math.cos(axis))
    cone = (along > 0.0) & (across <= along * math.tan(grid.half_cone) + 0.5 * res)
    dist = np.sqrt(dx * dx + dy * dy)
    out = np.zeros_like(dist)
    reach = min(r + grid.arc_mm / 2.0, grid.max_range_mm)
    out[cone & (dist < r - grid.arc_mm) & (dist <= reach)] -= grid.l_free
    if r <= grid.max_range_mm:
        out[cone & (dist >= r - grid.arc_mm / 2.0) & (dist <= reach)] += grid.l_occ
    return out


def test_each_reading_changes_exactly_the_cells_of_its_cone() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        grid = SonarGrid((0.0, 0.0, 8000.0, 6000.0))
        x, y = rng.uniform(0.0, 8000.0), rng.uniform(0.0, 6000.0)
        axis, r = rng.uniform(-math.pi, math.pi), rng.uniform(150.0, 3500.0)
        grid.integrate(x, y, axis, r)
        assert np.array_equal(grid.log_odds, _reference(grid, x, y, axis, r)), (x, y, axis, r)
