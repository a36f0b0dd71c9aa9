"""The one module where mm and degrees meet metres and radians (no rclpy needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.ros2.occupancy import FREE, OCCUPIED, rasterize
from fusion_runtime.ros2.units import (
    deg_s_to_rad_s,
    disc_echo_m,
    m_to_mm,
    mm_to_m,
    odom_twist,
    pose_covariance_m,
    pose_spread_mm,
    quaternion_to_yaw,
    rad_s_to_deg_s,
    range_mm_to_m,
    twist_to_cmd_vel,
    yaw_to_quaternion,
)
from p2dx_maps.world import World


def test_lengths_and_speeds() -> None:
    assert mm_to_m(1500.0) == 1.5
    assert m_to_mm(0.3) == pytest.approx(300.0)
    assert deg_s_to_rad_s(180.0) == pytest.approx(math.pi)
    assert rad_s_to_deg_s(math.pi / 2) == pytest.approx(90.0)
    assert odom_twist(250.0, -90.0) == pytest.approx((0.25, -math.pi / 2))
    assert math.isnan(mm_to_m(math.nan)) and mm_to_m(math.inf) == math.inf


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.3, math.pi / 2, -math.pi / 2, 3.0, -3.0, math.pi])
def test_yaw_quaternion_round_trip(yaw: float) -> None:
    q = yaw_to_quaternion(yaw)
    assert q[0] == 0.0 and q[1] == 0.0
    assert math.fsum(c * c for c in q) == pytest.approx(1.0)
    back = quaternion_to_yaw(*q)
    assert math.remainder(back - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert -math.pi <= back <= math.pi


def test_quaternion_yaw_of_rviz_goal_and_unnormalized() -> None:
    # RViz's 2D Goal Pose pointing +y: z = sin(pi/4), w = cos(pi/4)
    assert quaternion_to_yaw(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)) == \
        pytest.approx(math.pi / 2)
    assert quaternion_to_yaw(0.0, 0.0, 2.0, 2.0) == pytest.approx(math.pi / 2)  # scaled
    for bad in [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, math.inf, 1.0)]:
        with pytest.raises(ValueError, match="not a rotation"):
            quaternion_to_yaw(*bad)


def test_ranges_keep_inf_and_drop_nan() -> None:
    assert range_mm_to_m(1234.0) == pytest.approx(1.234)
    assert range_mm_to_m(math.inf) == math.inf  # REP-117: nothing within range
    assert range_mm_to_m(math.nan) is None  # never read: nothing to publish


def test_twist_to_cmd_vel_and_its_bounds() -> None:
    v, w = twist_to_cmd_vel(0.3, math.radians(20.0))
    assert v == pytest.approx(300.0) and w == pytest.approx(20.0)
    assert twist_to_cmd_vel(-2.0, -2 * math.pi) == pytest.approx((-2000.0, -360.0))
    with pytest.raises(ValueError, match="linear.x"):
        twist_to_cmd_vel(2.5, 0.0)
    with pytest.raises(ValueError, match="angular.z"):
        twist_to_cmd_vel(0.0, 7.0)
    for bad in [(math.nan, 0.0), (0.0, math.inf)]:
        with pytest.raises(ValueError, match="not finite"):
            twist_to_cmd_vel(*bad)


def test_disc_echo_in_base_link() -> None:
    # ARIA's disc 3 of a p2dx: (166, 27) mm, 10 deg
    x, y = disc_echo_m(166.0, 27.0, 10.0, 1000.0) or (0.0, 0.0)
    assert x == pytest.approx(0.166 + math.cos(math.radians(10.0)))
    assert y == pytest.approx(0.027 + math.sin(math.radians(10.0)))
    assert disc_echo_m(0.0, 0.0, 90.0, 500.0) == pytest.approx((0.0, 0.5))
    assert disc_echo_m(0.0, 0.0, 0.0, math.inf) is None
    assert disc_echo_m(0.0, 0.0, 0.0, math.nan) is None


def test_rasterized_segments_are_occupied_and_the_rest_free() -> None:
    walls = np.array([[0.0, 0.0, 2000.0, 0.0], [2000.0, 0.0, 2000.0, 1000.0]])
    world = World("L", walls, np.zeros((0, 4)))
    grid = rasterize(world, 50.0, margin_mm=500.0)
    assert grid.resolution_mm == 50.0
    assert grid.origin_mm == (-500.0, -500.0)
    assert (grid.width, grid.height) == (60, 40)  # 3 m x 2 m
    occupied = {(int(r), int(c)) for r, c in zip(*np.nonzero(grid.cells == OCCUPIED),
                                                 strict=True)}
    # the horizontal wall: row of y = 0 (index 10), columns of x = 0..2 m (10..50)
    assert {(10, c) for c in range(10, 50)} <= occupied
    # the vertical wall: column of x = 2 m (index 50), rows of y = 0..1 m
    assert {(r, 50) for r in range(10, 30)} <= occupied
    assert len(occupied) <= 41 + 21 + 2
    assert grid.cells[30, 20] == FREE


def test_a_huge_map_is_coarsened() -> None:
    world = World("far", np.array([[0.0, 0.0, 100_000.0, 100_000.0]]), np.zeros((0, 4)))
    grid = rasterize(world, 50.0, max_cells=1_000_000)
    assert grid.width * grid.height <= 1_000_000
    assert grid.resolution_mm >= 100.0


def test_pose_covariance_both_ways() -> None:
    # (0.1 m)^2 in x, (0.2 m)^2 in y, 0.01 m^2 between, (5 deg)^2 in yaw
    cov = pose_covariance_m((1e4, 1e4, 4e4, math.radians(5.0) ** 2))
    assert len(cov) == 36
    assert cov[0] == pytest.approx(0.01) and cov[7] == pytest.approx(0.04)
    assert cov[1] == cov[6] == pytest.approx(0.01)
    assert cov[35] == pytest.approx(math.radians(5.0) ** 2)
    assert cov[14] >= 1e6 and cov[21] >= 1e6 and cov[28] >= 1e6  # z, roll, pitch unknown
    std_mm, std_rad = pose_spread_mm(cov)
    assert std_mm == pytest.approx(200.0) and std_rad == pytest.approx(math.radians(5.0))
    # what RViz's "2D Pose Estimate" sends: 0.25 m^2 in x and y, 0.0685 rad^2 in yaw
    rviz = [0.0] * 36
    rviz[0] = rviz[7] = 0.25
    rviz[35] = 0.06853891909122467
    assert pose_spread_mm(rviz) == pytest.approx((500.0, math.radians(15.0)), rel=1e-3)
    with pytest.raises(ValueError, match="36"):
        pose_spread_mm([0.0] * 9)
    bad = list(rviz)
    bad[0] = math.nan
    with pytest.raises(ValueError, match="not finite"):
        pose_spread_mm(bad)
