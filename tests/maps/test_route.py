"""Ideal route: shortest among the safest routes; time and smoothness figures."""

import math
import time

import numpy as np
import pytest

from p2dx_maps.route import (
    NoRouteError,
    ideal_route,
    resample_route,
    route_smoothness_deg,
    route_time_s,
)
from p2dx_maps.world import World
from p2dx_maps.worlds import load_world


def test_office_ideal_route_is_17_m_along_the_centre_lines() -> None:
    office = load_world("office")
    t0 = time.perf_counter()
    route = ideal_route(office, (0.0, 0.0), (12000.0, 5000.0), 250.0)
    assert time.perf_counter() - t0 < 1.0
    assert route.length_mm == pytest.approx(17000.0, abs=100.0)
    pts = route.points
    np.testing.assert_array_equal(pts[0], [0.0, 0.0])
    np.testing.assert_array_equal(pts[-1], [12000.0, 5000.0])
    dense = resample_route(pts, 50.0)
    in_x_corridor = (np.abs(dense[:, 1]) <= 1000.0) & (dense[:, 0] <= 13000.0)
    in_y_corridor = (dense[:, 0] >= 11000.0) & (dense[:, 0] <= 13000.0)
    assert np.all(in_x_corridor | in_y_corridor)
    # Stays on the centre lines within one grid cell (+ the band's cell).
    off_centre = np.minimum(np.abs(dense[:, 1]), np.abs(dense[:, 0] - 12000.0))
    assert off_centre.max() <= 50.0
    assert route.min_clearance_mm == pytest.approx(1000.0 - 250.0, abs=50.0)


def test_euclidean_metric_cuts_the_corner() -> None:
    office = load_world("office")
    route = ideal_route(office, (0.0, 0.0), (12000.0, 5000.0), 250.0, metric="euclidean")
    # Rounding the inner corner by c* ~ 975 mm saves (2 - pi/2) * 975 ~ 418 mm.
    assert route.length_mm == pytest.approx(17000.0 - 418.0, abs=60.0)


def test_obstacles_lower_the_bottleneck() -> None:
    office = load_world("office")
    free = ideal_route(office, (0.0, 0.0), (12000.0, 5000.0), 250.0)
    boxed = ideal_route(office, (0.0, 0.0), (12000.0, 5000.0), 250.0, include_obstacles=True)
    assert 250.0 <= boxed.min_clearance_mm < free.min_clearance_mm
    # the passes beside the boxes (1.4 m) set the bottleneck
    assert boxed.min_clearance_mm == pytest.approx(420.0, abs=40.0)


def test_corridor_route_is_straight() -> None:
    world = load_world("corridor")
    route = ideal_route(world, (0.0, 0.0), (18000.0, 0.0), 250.0)
    assert route.length_mm == pytest.approx(18000.0, abs=1e-6)
    assert len(route.points) == 2


def test_no_route_errors() -> None:
    closed = World("closed", np.array([[-2000, -2000, 2000, -2000], [2000, -2000, 2000, 2000],
                                       [2000, 2000, -2000, 2000], [-2000, 2000, -2000, -2000],
                                       [500, -2000, 500, 2000]], float), np.zeros((0, 4)))
    with pytest.raises(NoRouteError, match="no route"):
        ideal_route(closed, (0.0, 0.0), (1200.0, 0.0), 250.0)
    with pytest.raises(NoRouteError, match="start point is within"):
        ideal_route(closed, (400.0, 0.0), (-1000.0, 0.0), 250.0)
    narrow = World("narrow", np.array([[-1000, 300, 5000, 300], [-1000, -300, 5000, -300]],
                                      float), np.zeros((0, 4)))
    with pytest.raises(NoRouteError, match="start point"):
        ideal_route(narrow, (0.0, 0.0), (4000.0, 0.0), 350.0)
    with pytest.raises(ValueError, match="metric"):
        ideal_route(closed, (0.0, 0.0), (-1000.0, 0.0), 250.0, metric="manhattan")


def test_time_and_smoothness_of_the_paper_route() -> None:
    assert route_time_s(17000.0, 300.0) == pytest.approx(56.667, abs=1e-3)
    l_route = np.array([[0.0, 0.0], [12000.0, 0.0], [12000.0, 5000.0]])
    # Samples every 60 mm (0..16980) plus the end: 285 points, 284 steps, 283 differences.
    assert route_smoothness_deg(l_route, 300.0, 0.2) == pytest.approx(90.0 / 283.0, abs=1e-9)
    assert round(route_smoothness_deg(l_route, 300.0, 0.2), 2) == 0.32
    assert route_smoothness_deg(np.array([[0.0, 0.0], [5000.0, 0.0]]), 300.0, 0.2) == 0.0
    with pytest.raises(ValueError):
        route_time_s(1.0, 0.0)


def _string_pull_one_at_a_time(points: np.ndarray, region: np.ndarray, grid: object) -> np.ndarray:
    """The shortcutting rule written out plainly: a sight line is clear when every sample,
    a quarter cell apart, lies in the region; jump to the last point before the first
    blocked one."""
    def visible(p: np.ndarray, q: np.ndarray) -> bool:
        res = grid.res  # type: ignore[attr-defined]
        n = max(2, int(math.ceil(float(np.hypot(*(q - p))) / (res / 4.0))) + 1)
        t = np.linspace(0.0, 1.0, n)
        r = np.rint((p[1] + t * (q[1] - p[1]) - grid.y0) / res).astype(int)  # type: ignore[attr-defined]
        c = np.rint((p[0] + t * (q[0] - p[0]) - grid.x0) / res).astype(int)  # type: ignore[attr-defined]
        return bool(np.all(region[r, c]))

    out, i, last = [points[0]], 0, len(points) - 1
    while i < last:
        j = i + 1
        while j < last and visible(points[i], points[j + 1]):
            j += 1
        out.append(points[j])
        i = j
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_batched_sight_lines_pull_the_same_string(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """_string_pull tests its sight lines a batch at a time: on random offices (with and
    without their boxes) the route is the same, point for point, as one line at a time."""
    import p2dx_maps.route as route_module
    from p2dx_maps.world_gen import random_office

    world = random_office(seed)
    for boxes in (False, True):
        fast = ideal_route(world, world.start[:2], world.goal, 250.0, include_obstacles=boxes)
        monkeypatch.setattr(route_module, "_string_pull", _string_pull_one_at_a_time)
        plain = ideal_route(world, world.start[:2], world.goal, 250.0, include_obstacles=boxes)
        monkeypatch.undo()
        assert np.array_equal(fast.points, plain.points)
        assert fast.length_mm == plain.length_mm
