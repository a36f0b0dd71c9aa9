"""Robot parameter tables, lookup, overrides and unit conversions."""

from __future__ import annotations

import math

import pytest

from p2dx_bridge import (
    ANGLE_CONV_EXACT,
    ROBOT_PARAMS,
    SonarPose,
    UnknownRobotType,
    encode_heading,
    encode_position,
    mm_to_pos_units,
    params_for,
    range_to_raw,
    raw_to_range_mm,
    rotvel_to_raw,
    vel2_to_mm_s,
    vel_to_raw,
)


def test_p2dx_values() -> None:
    p = params_for("P2DX")
    assert p is ROBOT_PARAMS["p2dx"]
    assert (p.dist_conv, p.range_conv, p.vel_conv, p.diff_conv, p.vel2_divisor) == (
        0.84, 0.268, 1.0, 0.0056, 20.0,
    )
    assert p.angle_conv_rad == 2 * math.pi / 4096 == ANGLE_CONV_EXACT
    assert abs(p.angle_conv_rad - 0.001534) < 1e-6
    assert (p.radius_mm, p.width_mm, p.length_mm) == (250.0, 425.0, 511.0)
    assert (p.length_front_mm, p.length_rear_mm) == (210.0, 301.0)
    assert (p.max_vel_mm_s, p.max_rvel_deg_s) == (2200.0, 500.0)
    assert (p.trans_accel_mm_s2, p.rot_accel_deg_s2) == (1000.0, 100.0)
    assert (p.sonar_max_range_mm, p.sonar_min_range_mm) == (5000.0, 100.0)
    assert len(p.sonar_poses) == 16
    assert p.sonar_poses[0] == SonarPose(69, 136, 90)
    assert p.sonar_poses[11] == SonarPose(-255, -27, -170)
    assert p.sonar_poses[15] == SonarPose(-157, 136, 90)


def test_other_types() -> None:
    assert set(ROBOT_PARAMS) == {"p2dx", "p3dx", "p3dx-sh", "p2de"}
    assert (params_for("p3dx").dist_conv, params_for("p3dx").range_conv) == (0.485, 1.0)
    assert params_for("P3DX-SH").dist_conv == 1.0
    assert (params_for(" p2de ").dist_conv, params_for("p2de").range_conv) == (0.969, 0.268)
    for p in ROBOT_PARAMS.values():
        assert p.sonar_poses == ROBOT_PARAMS["p2dx"].sonar_poses


def test_unknown_subtype() -> None:
    with pytest.raises(UnknownRobotType, match=r"'p9zz'.*p2de, p2dx, p3dx, p3dx-sh"):
        params_for("p9zz")


def test_overrides() -> None:
    p = params_for("p2dx", {"dist_conv": 1.0, "max_vel_mm_s": 300})
    assert (p.dist_conv, p.max_vel_mm_s, p.range_conv) == (1.0, 300.0, 0.268)
    assert ROBOT_PARAMS["p2dx"].dist_conv == 0.84
    with pytest.raises(ValueError, match="'dist_convv'"):
        params_for("p2dx", {"dist_convv": 1.0})
    with pytest.raises(ValueError, match="'sonar_poses'"):
        params_for("p2dx", {"sonar_poses": 1.0})
    with pytest.raises(ValueError, match="range_conv"):
        params_for("p2dx", {"range_conv": 0.0})


def test_conversions() -> None:
    p = params_for("p2dx")
    assert mm_to_pos_units(1000, p) == 1190
    assert encode_position(1000, p) == 0x04A6
    assert encode_position(-500, p) == 0xFDAD  # 16-bit wrap; low 15 bits 0x7DAD as in 8
    assert encode_position(-500, p) & 0x7FFF == 0x7DAD
    assert encode_heading(math.pi / 2, p) == 1024
    assert encode_heading(-math.pi / 2, p) == 3072
    assert range_to_raw(1500, p) == 5597
    assert range_to_raw(4000, p) == 14925
    assert range_to_raw(1e9, p) == 0xFFFF
    assert raw_to_range_mm(5597, p) == pytest.approx(1500.0, abs=0.2)
    assert vel_to_raw(-200.4, p) == -200
    assert rotvel_to_raw(-12.34) == -123
    assert vel2_to_mm_s(0xFF, 0x05, p) == (-20.0, 100.0)
