"""Host-side RobotState: odometry integration with wraps, velocities, battery, sonar."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from p2dx_bridge import RobotState, Sip, SipTail, SonarReading, params_for
from p2dx_bridge.robot_state import HOLD_MAX_TURN_RAD

P = params_for("p2dx")


def _sip(**changes: object) -> Sip:
    base = Sip(0x32, 0, 0, 0, 0, 0, 130, 0, 0, 0, 0, (), 0, 0, 0, 0, 0)
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def test_first_sip_is_origin() -> None:
    s = RobotState(P)
    s.update(_sip(xpos=5000, ypos=300, thpos=700), 1.0)
    assert (s.x_mm, s.y_mm, s.th_unwrapped_rad) == (0.0, 0.0, 0.0)
    assert (s.sips, s.last_sip_t) == (1, 1.0)


def test_position_wrap_is_continuous() -> None:
    # ARCOS 10.15: raw XPOS 0x7F00 -> 0x0010 is +0x110 units, not a 27.5 m jump.
    s = RobotState(P)
    s.update(_sip(xpos=0x7F00), 0.0)
    s.update(_sip(xpos=0x0010), 0.1)
    assert s.x_mm == pytest.approx(0x110 * 0.84)
    s.update(_sip(xpos=0x7F00), 0.2)  # and back again
    assert s.x_mm == pytest.approx(0.0, abs=1e-9)
    # 16-bit two's complement values give the same deltas as 15-bit ones.
    s.update(_sip(xpos=0xFF00 + 0x10), 0.3)
    assert s.x_mm == pytest.approx(0x10 * 0.84)


def test_heading_wrap_is_continuous() -> None:
    s = RobotState(P)
    s.update(_sip(thpos=4090), 0.0)
    s.update(_sip(thpos=5), 0.1)
    assert s.th_unwrapped_rad == pytest.approx(11 * 2 * math.pi / 4096)
    s2 = RobotState(P)
    s2.update(_sip(thpos=0), 0.0)
    for k in range(1, 9):  # eight quarter turns, signed +-2048 style values
        th = (k * 1024) % 4096
        s2.update(_sip(thpos=th - 4096 if th >= 2048 else th), 0.1 * k)
    assert s2.th_unwrapped_rad == pytest.approx(4 * math.pi)
    assert s2.heading_rad == pytest.approx(0.0, abs=1e-12)


def test_heading_normalisation() -> None:
    s = RobotState(P)
    s.update(_sip(thpos=0), 0.0)
    s.update(_sip(thpos=2048), 0.1)  # exactly half a turn
    assert s.th_unwrapped_rad == pytest.approx(-math.pi)  # ambiguous half turn: -2048
    assert s.heading_rad == math.pi  # (-pi, pi]
    s.update(_sip(thpos=3072), 0.2)
    assert s.th_unwrapped_rad == pytest.approx(-0.5 * math.pi)
    assert s.th_rad == pytest.approx(-0.5 * math.pi)


def test_motion_in_heading_frame_at_connect() -> None:
    s = RobotState(P)
    s.update(_sip(thpos=1024), 0.0)  # robot faces raw +y at connect
    s.update(_sip(ypos=100), 0.1)
    assert s.x_mm == pytest.approx(84.0)
    assert s.y_mm == pytest.approx(0.0, abs=1e-9)


def test_velocities_battery_flags() -> None:
    s = RobotState(P)
    s.update(_sip(lvel=100, rvel=300, rotvel=-125, battery=120, battery_x10=131,
                  stall=0x0101, flags=0x0003), 0.0)
    assert (s.left_mm_s, s.right_mm_s, s.v_mm_s) == (100.0, 300.0, 200.0)
    assert s.w_deg_s == -12.5
    assert s.battery_v == pytest.approx(13.1)
    assert s.stall_left and s.stall_right and s.motors_enabled and s.sonar_enabled
    s.update(_sip(lvel=100, rvel=300, tail=SipTail.P2OS, battery=120, stall=0x0100), 0.1)
    assert s.w_deg_s == pytest.approx(math.degrees(100 * 0.0056))
    assert s.battery_v == pytest.approx(12.0)
    assert (s.stall_left, s.stall_right, s.motors_enabled, s.sonar_enabled) == (
        False, True, False, False,
    )


def test_sonar_ranges() -> None:
    s = RobotState(P)
    assert s.ranges_mm.shape == (16,) and np.isnan(s.range_t).all()
    s.update(_sip(sonar=(SonarReading(3, 5597), SonarReading(12, 18657),
                         SonarReading(16, 100), SonarReading(40, 1))), 1.0)
    assert s.ranges_mm[3] == pytest.approx(1500.0, abs=0.1)
    assert s.ranges_mm[12] == math.inf
    assert np.isnan(s.ranges_mm[0])
    assert s.range_t[3] == 1.0 and s.range_t[12] == 1.0
    assert s.bad_sonar_numbers == 2
    assert s.last_sonar_numbers == (3, 12)
    s.update(_sip(sonar=(SonarReading(5, 1000),)), 1.5)
    fresh = s.fresh_ranges(now=1.6, max_age_s=0.3)
    assert fresh[5] == pytest.approx(268.0)
    assert np.isnan(fresh[3]) and np.isnan(fresh[0])
    assert s.ranges_mm[3] == pytest.approx(1500.0, abs=0.1)  # fresh_ranges copies
    assert s.fresh_ranges(now=1.6, max_age_s=1.0)[12] == math.inf


def _raw(mm: float) -> int:
    """The SIP's raw sonar count for ``mm`` (p2dx range_conv)."""
    return round(mm / P.range_conv)


def test_held_ranges_carry_a_reading_to_the_current_pose() -> None:
    s = RobotState(P)
    # disc 3 looks ahead (+10 deg), disc 0 to the left (90 deg), disc 12 hears no echo
    s.update(_sip(sonar=(SonarReading(3, _raw(1000.0)), SonarReading(0, _raw(800.0)),
                         SonarReading(12, 18657))), 0.0)
    front, left = float(s.ranges_mm[3]), float(s.ranges_mm[0])
    now = s.held_ranges(0.0, 0.3, 2.0)
    assert now[3] == front and now[0] == left
    assert now[12] == math.inf and np.isnan(now[5])  # never read: nan
    # 238 units forward (~200 mm), no new readings. While a reading is fresh it is used as
    # read; once older it is carried: the obstacle ahead is nearer by the distance driven
    # along disc 3's axis, the wall on the left is as far as before.
    s.update(_sip(xpos=238), 0.2)
    d = 238 * P.dist_conv
    assert s.held_ranges(0.2, 0.3, 2.0)[3] == front
    s.update(_sip(xpos=238), 0.5)
    held = s.held_ranges(0.5, 0.3, 2.0)
    assert held[3] == pytest.approx(front - d * math.cos(math.radians(10.0)))
    assert held[0] == pytest.approx(left, abs=1e-9)
    assert held[12] == math.inf
    assert np.isnan(s.held_ranges(2.1, 0.3, 2.0)).all()  # older than hold_s: dropped
    # a turn of ~10 deg on the spot: the plane is still in the disc's beam, and the range along
    # the disc's axis is its distance from the plane, which only the disc's own displacement
    # changes (it sits 168 mm off the centre), over the cosine of the turn
    s.update(_sip(xpos=238, thpos=114), 0.6)
    turn = 114 * P.angle_conv_rad
    q = P.sonar_poses[3]
    a0 = math.radians(q.th_deg)
    c, s_ = math.cos(turn), math.sin(turn)
    moved = (d + c * q.x_mm - s_ * q.y_mm - q.x_mm, s_ * q.x_mm + c * q.y_mm - q.y_mm)
    turned = s.held_ranges(0.6, 0.3, 2.0)
    plane = front - moved[0] * math.cos(a0) - moved[1] * math.sin(a0)
    assert turned[3] == pytest.approx(plane / c)
    q0 = P.sonar_poses[0]  # the left disc: its axis (90 deg) is the y axis of the old frame
    moved0_y = s_ * q0.x_mm + c * q0.y_mm - q0.y_mm
    assert turned[0] == pytest.approx((left - moved0_y) / c)
    assert turned[12] == math.inf
    # a new reading replaces the held one as it is
    s.update(_sip(xpos=238, thpos=228, sonar=(SonarReading(3, _raw(700.0)),)), 0.8)
    assert s.held_ranges(0.8, 0.3, 2.0)[3] == s.ranges_mm[3]


def test_held_ranges_drop_a_reading_once_the_robot_has_turned_past_the_beam() -> None:
    # Turning on the spot must not drag an old echo round with the robot: past the beam's
    # half-angle the disc looks at another surface, so the held reading is dropped (nan)
    # rather than put in the new direction. A fresh reading is used as read whatever the turn.
    s = RobotState(P)
    s.update(_sip(sonar=(SonarReading(3, _raw(600.0)), SonarReading(0, _raw(800.0)))), 0.0)
    limit = round(HOLD_MAX_TURN_RAD / P.angle_conv_rad)  # SIP heading units
    s.update(_sip(thpos=limit - 2), 0.2)
    assert s.held_ranges(0.2, 0.3, 2.0)[3] == s.ranges_mm[3]  # fresh: as read
    s.update(_sip(thpos=limit - 2), 0.5)
    assert np.isfinite(s.held_ranges(0.5, 0.3, 2.0)[[0, 3]]).all()  # within the beam: carried
    for th in (limit + 2, -(limit + 2)):
        s.update(_sip(thpos=th % 4096), 0.6)
        assert np.isnan(s.held_ranges(0.6, 0.3, 2.0)[[0, 3]]).all()


def test_held_ranges_drop_a_plane_the_robot_has_passed() -> None:
    s = RobotState(P)
    s.update(_sip(sonar=(SonarReading(3, _raw(300.0)),)), 0.0)
    s.update(_sip(xpos=600), 0.5)  # ~500 mm on: past the 300 mm echo
    assert np.isnan(s.held_ranges(0.5, 0.3, 2.0)[3])


def _held_whole_array(s: RobotState, now: float, fresh_s: float, hold_s: float,
                      max_turn_rad: float = HOLD_MAX_TURN_RAD) -> np.ndarray:
    """The held ranges in whole-array form: the plane-carrying rule written once more with
    numpy over all discs, as the reference the per-disc loop must equal bit for bit."""
    age = now - s.range_t
    out = np.where(age <= fresh_s, s.ranges_mm, np.nan)
    then = s.range_pose
    c0, s0 = np.cos(then[:, 2]), np.sin(then[:, 2])
    c1, s1 = math.cos(s.th_unwrapped_rad), math.sin(s.th_unwrapped_rad)
    dx = np.array([q.x_mm for q in P.sonar_poses], dtype=float)
    dy = np.array([q.y_mm for q in P.sonar_poses], dtype=float)
    mx = s.x_mm + c1 * dx - s1 * dy - (then[:, 0] + c0 * dx - s0 * dy)
    my = s.y_mm + s1 * dx + c1 * dy - (then[:, 1] + s0 * dx + c0 * dy)
    axis = then[:, 2] + np.radians([q.th_deg for q in P.sonar_poses])
    turn = s.th_unwrapped_rad - then[:, 2]
    with np.errstate(invalid="ignore"):
        carried = (s.ranges_mm - (mx * np.cos(axis) + my * np.sin(axis))) / np.cos(turn)
        held = (age > fresh_s) & (age <= hold_s) & (carried > 0.0) & (np.abs(turn) <= max_turn_rad)
    result: np.ndarray = np.where(held, carried, out)
    return result


def test_held_ranges_equal_the_whole_array_rule_bit_for_bit() -> None:
    # random readings (echoes, no echo, never read), ages on both sides of both limits,
    # poses and turns on both sides of the beam's half-angle
    rng = np.random.default_rng(11)
    s = RobotState(P)
    n = len(P.sonar_poses)
    kinds = {"fresh": 0, "carried": 0, "dropped": 0}
    for _ in range(3000):
        s.ranges_mm = np.where(rng.random(n) < 0.1, np.inf, rng.uniform(100.0, 5000.0, n))
        s.range_t = rng.uniform(0.0, 3.0, n)
        never = rng.random(n) < 0.1
        s.ranges_mm[never] = np.nan
        s.range_t[never] = np.nan
        s.range_pose = np.column_stack((rng.uniform(-600, 600, n), rng.uniform(-600, 600, n),
                                        rng.uniform(-0.5, 0.5, n)))
        s.range_pose[never] = np.nan
        s.x_mm, s.y_mm = rng.uniform(-600, 600, 2).tolist()
        s.th_unwrapped_rad = float(rng.uniform(-0.5, 0.5))
        got = s.held_ranges(3.0, 0.3, 2.0)
        want = _held_whole_array(s, 3.0, 0.3, 2.0)
        assert got.tobytes() == want.tobytes()
        age = 3.0 - s.range_t
        kinds["fresh"] += int(np.sum(age <= 0.3))
        kinds["carried"] += int(np.sum((age > 0.3) & np.isfinite(got)))
        kinds["dropped"] += int(np.sum((age > 0.3) & (age <= 2.0) & np.isnan(got)))
    assert min(kinds.values()) > 1000, kinds  # each case was met many times
    # all fresh: the ranges as read, a copy
    s.range_t = np.where(np.isnan(s.ranges_mm), np.nan, 2.9)
    got = s.held_ranges(3.0, 0.3, 2.0)
    assert got.tobytes() == s.ranges_mm.tobytes() and got is not s.ranges_mm


def test_echo_points_put_each_range_at_its_disc_in_the_robot_frame() -> None:
    ranges = np.full(len(P.sonar_poses), np.nan)
    ranges[0], ranges[3], ranges[12], ranges[5] = 800.0, 1000.0, math.inf, 2500.0
    pts = RobotState(P).echo_points(ranges, max_mm=2000.0)
    assert pts.shape == (2, 2)  # nan, inf and beyond max_mm are left out
    for k, row in zip((0, 3), pts, strict=True):
        q = P.sonar_poses[k]
        a = math.radians(q.th_deg)
        assert row == pytest.approx([q.x_mm + ranges[k] * math.cos(a),
                                     q.y_mm + ranges[k] * math.sin(a)])
    # disc 0 looks left (+90 deg): its echo is to the robot's left, beside the disc
    assert pts[0][1] > 800.0 and abs(pts[0][0] - P.sonar_poses[0].x_mm) < 1e-6


def test_latest_echo_points_are_the_latest_sips_readings_only() -> None:
    s = RobotState(P)
    s.update(_sip(sonar=(SonarReading(0, _raw(800.0)),)), 0.0)
    # the next SIP reads disc 3 at 1 m, disc 5 beyond 2 m and disc 12 with no echo
    s.update(_sip(sonar=(SonarReading(3, _raw(1000.0)), SonarReading(5, _raw(2500.0)),
                         SonarReading(12, 18657))), 0.1)
    pts = s.latest_echo_points(max_mm=2000.0)
    assert len(pts) == 1  # disc 0 was an earlier SIP's; 5 is too far, 12 saw nothing
    ranges = np.full(len(P.sonar_poses), np.nan)
    ranges[3] = s.ranges_mm[3]
    assert pts[0] == pytest.approx(tuple(s.echo_points(ranges, max_mm=2000.0)[0]))
