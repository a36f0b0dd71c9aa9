"""Percept from sonar ranges: aggregates, nan/inf handling, walls and corridors from geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import PerceptionConfig
from fusion_runtime.fusion.perception import SonarGeometry, as_pose_tuples, perceive
from tests.support.sonar_geometry import P2DX, ray_ranges

CFG = PerceptionConfig()
GEO = SonarGeometry(P2DX)




CORRIDOR = [(-1e5, 800, 1e5, 800), (-1e5, -800, 1e5, -800)]


def test_open_space() -> None:
    p = perceive(np.full(16, math.inf), GEO, CFG)
    assert (p.d_min_mm, p.d_left_mm, p.d_right_mm) == (math.inf, math.inf, math.inf)
    assert p.obstacle_mm == math.inf
    assert p.wall_left is None and p.wall_right is None and p.corridor is None


def test_all_stale_is_nan() -> None:
    p = perceive(np.full(16, math.nan), GEO, CFG)
    assert math.isnan(p.d_min_mm) and math.isnan(p.d_left_mm) and math.isnan(p.obstacle_mm)
    assert p.wall_left is None


def test_least_skips_nan_and_far_readings_are_inf() -> None:
    r = np.full(16, math.nan)
    r[2], r[3], r[4], r[5] = 1200.0, math.nan, 7000.0, 900.0
    p = perceive(r, GEO, CFG)
    assert p.d_min_mm == 900.0
    r[5] = 5000.0  # at max range -> no echo
    assert perceive(r, GEO, CFG).d_min_mm == 1200.0


def test_straight_corridor_centred() -> None:
    p = perceive(ray_ranges(0, 0, 0, CORRIDOR), GEO, CFG)
    assert p.d_left_mm == pytest.approx(664.0)
    assert p.d_right_mm == pytest.approx(664.0)
    assert p.wall_left is not None and p.wall_right is not None
    assert p.wall_left.distance_mm == pytest.approx(800.0)
    assert p.wall_left.angle_rad == pytest.approx(0.0, abs=1e-12)
    assert (p.wall_left.side, p.wall_right.side) == (1, -1)
    assert p.corridor is not None
    assert p.corridor.width_mm == pytest.approx(1600.0)
    assert p.corridor.offset_mm == pytest.approx(0.0, abs=1e-9)


def test_corridor_offset_and_angle() -> None:
    p = perceive(ray_ranges(0, -200, 0.1, CORRIDOR), GEO, CFG)
    assert p.wall_left is not None and p.wall_right is not None and p.corridor is not None
    assert p.wall_left.distance_mm == pytest.approx(1000.0)
    assert p.wall_right.distance_mm == pytest.approx(600.0)
    assert p.wall_left.angle_rad == pytest.approx(-0.1)
    assert p.corridor.offset_mm == pytest.approx(200.0)  # axis on the robot's left
    assert p.corridor.angle_rad == pytest.approx(-0.1)


def test_single_wall_is_not_a_corridor_and_far_wall_ignored() -> None:
    p = perceive(ray_ranges(0, 0, 0, [(-1e5, -700, 1e5, -700)]), GEO, CFG)
    assert p.wall_left is None and p.corridor is None
    assert p.wall_right is not None and p.wall_right.distance_mm == pytest.approx(700.0)
    p = perceive(ray_ranges(0, 0, 0, [(-1e5, 2500, 1e5, 2500)]), GEO, CFG)
    assert p.wall_left is None  # 2500 > wall_max_dist_mm


def test_wide_space_is_not_a_corridor() -> None:
    segs = [(-1e5, 1900, 1e5, 1900), (-1e5, -1900, 1e5, -1900)]
    p = perceive(ray_ranges(0, 0, 0, segs), GEO, CFG)
    assert p.wall_left is not None and p.wall_right is not None
    assert p.corridor is None  # 3800 > corridor_max_width_mm


def test_obstacle_ahead() -> None:
    p = perceive(ray_ranges(0, 0, 0, [(566, -5000, 566, 5000)]), GEO, CFG)
    assert p.d_min_mm == pytest.approx(400.0 / math.cos(math.radians(10)))
    # nearest echo point from the centre: discs 3 and 4 tie; disc 3 (left) is found first
    px, py = 566.0, 27 + 400.0 * math.tan(math.radians(10))
    assert p.obstacle_mm == pytest.approx(math.hypot(px, py))
    assert p.obstacle_bearing_rad == pytest.approx(math.atan2(py, px))
    assert p.front_left_mm == pytest.approx(p.front_right_mm)


def test_pose_objects_and_length_check() -> None:
    class SP:
        def __init__(self, x: float, y: float, th: float) -> None:
            self.x_mm, self.y_mm, self.th_deg = x, y, th

    assert as_pose_tuples([SP(1, 2, 3)]) == ((1.0, 2.0, 3.0),)
    with pytest.raises(ValueError, match="expected 16 sonar ranges, got 8"):
        perceive(np.zeros(8), GEO, CFG)
    p = perceive(list(ray_ranges(0, 0, 0, CORRIDOR)), P2DX, CFG)
    assert p.corridor is not None


def test_echoes_are_obstacle_disc_points_in_disc_order() -> None:
    r = ray_ranges(0, 0, 0, [(566, -5000, 566, 5000)])
    p = perceive(r, GEO, CFG)
    want = []
    for i in CFG.obstacle_discs:  # (1, 2, 3, 4, 5, 6): 50, 30, 10, -10, -30, -50 deg
        sx, sy, sth = P2DX[i]
        want.append((566.0, sy + (566.0 - sx) * math.tan(math.radians(sth))))
    assert len(p.echoes) == 6
    for got, exp in zip(p.echoes, want, strict=False):
        assert got == pytest.approx(exp, abs=1e-9)
    # stale (nan) and no-echo (inf / at max range) discs give no echo point
    r[2], r[5], r[6] = math.nan, math.inf, 5000.0
    p = perceive(r, GEO, CFG)
    assert [e[1] for e in p.echoes] == pytest.approx([want[0][1], want[2][1], want[3][1]])
    assert perceive(np.full(16, math.inf), GEO, CFG).echoes == ()


def _left_pair(front: float, rear: float) -> np.ndarray:
    r = np.full(16, math.inf)
    r[0], r[15] = front, rear  # discs 0 (69, 136, 90 deg) and 15 (-157, 136, 90 deg)
    return r


def test_steep_side_lines_are_not_walls() -> None:
    dx = 69.0 + 157.0
    for deg, is_wall in ((23.0, True), (34.0, True), (36.0, False), (72.0, False)):
        rear = 500.0
        front = rear + dx * math.tan(math.radians(deg))
        wl = perceive(_left_pair(front, rear), GEO, CFG).wall_left
        if is_wall:
            assert wl is not None and wl.angle_rad == pytest.approx(math.radians(deg))
            # perpendicular distance from the centre to the line through both echo points
            a = math.radians(deg)
            assert wl.distance_mm == pytest.approx(abs(-157.0 * math.sin(a) - 636.0 * math.cos(a)))
        else:
            assert wl is None
    # the limit is configurable
    wide = PerceptionConfig(wall_max_angle_deg=80.0)
    front = 500.0 + dx * math.tan(math.radians(72.0))
    wl = perceive(_left_pair(front, 500.0), GEO, wide).wall_left
    assert wl is not None and wl.angle_rad == pytest.approx(math.radians(72.0))
