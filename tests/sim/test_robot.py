"""Robot dynamics: accel limits, setpoint modes, eq. (1), collisions/stall, odometry."""

import math

import numpy as np
import pytest

from p2dx_maps.world import World
from sim_device.robot import (
    AngularDynamics,
    DiffDriveRobot,
    MotionLimits,
    OdometryError,
    RobotGeometry,
)

EMPTY = World("empty", np.zeros((0, 4)), np.zeros((0, 4)))
WALL_AHEAD = World("wall", np.array([[1000.0, -3000.0, 1000.0, 3000.0]]), np.zeros((0, 4)))


def enabled(**kwargs: object) -> DiffDriveRobot:
    robot = DiffDriveRobot(**kwargs)  # type: ignore[arg-type]
    robot.set_motors_enabled(True)
    return robot


def test_accel_limited_start() -> None:
    robot = enabled(limits=MotionLimits(trans_accel=300.0))
    robot.set_velocity(200.0)
    robot.advance(2.0, EMPTY)
    expected = 200.0 * 2.0 - 200.0 ** 2 / (2.0 * 300.0)
    assert robot.true_pose[0] == pytest.approx(expected, rel=0.02)
    assert robot.wheel_speeds == pytest.approx((200.0, 200.0))
    assert robot.true_pose[1] == 0.0 and robot.true_pose[2] == 0.0


def test_seta_negative_sets_decel() -> None:
    robot = enabled()
    robot.set_trans_accel(1000.0)
    robot.set_trans_accel(-100.0)
    assert (robot.trans_accel, robot.trans_decel) == (1000.0, 100.0)
    robot.set_velocity(500.0)
    robot.advance(1.0, EMPTY)
    robot.set_velocity(0.0)
    robot.advance(2.0, EMPTY)
    assert robot.velocity[0] == pytest.approx(300.0)   # 500 - 100 * 2
    robot.set_rot_accel(-50.0)
    assert robot.rot_decel == pytest.approx(math.radians(50.0))


def test_max_vel_clamps_setpoint() -> None:
    robot = enabled(limits=MotionLimits(trans_accel=10000.0))
    robot.set_max_vel(400.0)
    robot.set_velocity(1000.0)
    robot.advance(1.0, EMPTY)
    assert robot.velocity[0] == pytest.approx(400.0)


def test_motors_disabled_ignores_motion() -> None:
    robot = DiffDriveRobot()
    assert robot.set_velocity(200.0) is False
    robot.advance(1.0, EMPTY)
    assert robot.true_pose == (0.0, 0.0, 0.0)
    robot.set_motors_enabled(True)
    robot.set_velocity(200.0)
    robot.advance(1.0, EMPTY)
    robot.set_motors_enabled(False)
    robot.advance(1.0, EMPTY)
    assert robot.velocity[0] == 0.0 and robot.wheel_speeds == (0.0, 0.0)


def test_hold_keeps_setpoints() -> None:
    robot = enabled(limits=MotionLimits(trans_accel=1000.0, trans_decel=1000.0))
    robot.set_velocity(200.0)
    robot.advance(1.0, EMPTY)
    robot.hold = True
    robot.advance(1.0, EMPTY)
    assert robot.velocity[0] == 0.0
    robot.hold = False
    robot.advance(1.0, EMPTY)
    assert robot.velocity[0] == pytest.approx(200.0)


def test_drive_into_wall_stops_short_with_stall() -> None:
    robot = enabled()
    robot.set_velocity(400.0)
    robot.advance(6.0, WALL_AHEAD)
    x = robot.true_pose[0]
    assert 1000.0 - 210.0 - 1.0 < x <= 1000.0 - 210.0       # front 210 mm, no penetration
    assert robot.stall_left and robot.stall_right
    assert robot.collisions == 1
    assert robot.wheel_speeds == pytest.approx((0.0, 0.0), abs=1e-3)
    robot.advance(1.0, WALL_AHEAD)
    assert robot.collisions == 1                            # one contact, one event
    robot.set_velocity(-200.0)
    robot.advance(3.0, WALL_AHEAD)
    assert not robot.stall_left and robot.true_pose[0] < x - 100.0
    robot.set_velocity(300.0)
    robot.advance(5.0, WALL_AHEAD)
    assert robot.collisions == 2


def test_rotation_in_place_allowed_at_the_wall() -> None:
    robot = enabled(geometry=RobotGeometry(footprint="circle", radius_mm=250.0))
    robot.set_velocity(300.0)
    robot.advance(5.0, WALL_AHEAD)
    assert robot.true_pose[0] == pytest.approx(750.0, abs=1.0)
    robot.set_rot_velocity(45.0)
    robot.advance(2.0, WALL_AHEAD)
    assert robot.true_pose[2] > math.radians(30.0)
    assert WALL_AHEAD.clearance(np.array([robot.true_pose[:2]]))[0] >= 250.0


def test_eq1_angular_response_settles_to_setpoint() -> None:
    robot = enabled(dynamics=AngularDynamics(k=100.0, a=14.0, b=100.0),
                    limits=MotionLimits(rot_accel=10000.0))
    robot.set_rot_velocity(30.0)
    peak = 0.0
    for _ in range(200):
        robot.step(0.01, EMPTY)
        peak = max(peak, math.degrees(robot.velocity[1]))
    assert math.degrees(robot.velocity[1]) == pytest.approx(30.0, rel=0.01)
    assert peak > 30.3                     # zeta = 0.7: a small overshoot (~4.6 %)
    assert peak < 32.0


def test_eq1_off_is_first_order_tracking() -> None:
    robot = enabled(dynamics=AngularDynamics(enabled=False), limits=MotionLimits(rot_accel=60.0))
    robot.set_rot_velocity(30.0)
    robot.advance(0.25, EMPTY)
    assert math.degrees(robot.velocity[1]) == pytest.approx(15.0, abs=0.1)
    robot.advance(1.0, EMPTY)
    assert math.degrees(robot.velocity[1]) == pytest.approx(30.0)


@pytest.mark.parametrize("dynamics", [True, False])
def test_head_and_dhead(dynamics: bool) -> None:
    robot = enabled(dynamics=AngularDynamics(enabled=dynamics))
    robot.set_heading(90.0)
    robot.advance(8.0, EMPTY)
    assert math.degrees(robot.odometry_pose[2]) == pytest.approx(90.0, abs=0.5)
    robot.set_delta_heading(-180.0)
    robot.advance(10.0, EMPTY)
    assert math.degrees(robot.odometry_pose[2]) == pytest.approx(-90.0, abs=0.5)
    robot.set_heading(-90.0 + 360.0)      # HEAD is taken mod 360
    robot.advance(1.0, EMPTY)
    assert math.degrees(robot.odometry_pose[2]) == pytest.approx(-90.0, abs=0.5)


def test_move_distance_then_stops() -> None:
    robot = enabled()
    robot.set_max_vel(500.0)
    robot.move(1000.0)
    robot.advance(10.0, EMPTY)
    assert robot.odometry_pose[0] == pytest.approx(1000.0, abs=2.0)
    assert robot.velocity[0] == 0.0


def test_vel2_wheels() -> None:
    robot = enabled(limits=MotionLimits(trans_accel=10000.0, rot_accel=10000.0),
                    dynamics=AngularDynamics(enabled=False))
    robot.set_wheels(-20.0, 100.0)
    robot.advance(1.0, EMPTY)
    assert robot.wheel_speeds == pytest.approx((-20.0, 100.0))


def test_e_stop_is_immediate_and_stop_decelerates() -> None:
    robot = enabled()
    robot.set_velocity(300.0)
    robot.advance(2.0, EMPTY)
    robot.stop()
    robot.step(0.01, EMPTY)
    assert robot.velocity[0] == pytest.approx(297.0)
    robot.e_stop()
    robot.step(0.01, EMPTY)
    assert robot.velocity == (0.0, 0.0)


def test_odometry_equals_truth_without_error() -> None:
    robot = enabled()
    robot.set_velocity(300.0)
    robot.set_rot_velocity(20.0)
    robot.advance(5.0, EMPTY)
    robot.set_heading(-45.0)
    robot.advance(3.0, EMPTY)
    assert robot.odometry_pose == robot.true_pose
    robot.reset_odometry()
    assert robot.odometry_pose == (0.0, 0.0, 0.0)


def test_odometry_error_drifts_and_is_deterministic() -> None:
    def run(seed: int) -> tuple[float, float, float]:
        robot = enabled(odometry_error=OdometryError(right_scale=1.01, noise_std=0.01),
                        rng=np.random.default_rng(seed))
        robot.set_velocity(300.0)
        robot.advance(5.0, EMPTY)
        assert robot.odometry_pose != robot.true_pose
        assert robot.true_pose[1] == 0.0
        return robot.odometry_pose

    assert run(3) == run(3)
    assert run(3) != run(4)
    assert run(3)[2] > 0.0                       # right wheel over-reads: turns left


def test_step_rejects_large_dt() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        DiffDriveRobot().step(0.02, EMPTY)


def test_emulator_shorthands_and_limit_properties() -> None:
    robot = DiffDriveRobot(radius_mm=240.0, max_vel_mm_s=2200.0, max_rvel_deg_s=500.0,
                           angular_dynamics=False, odometry_noise=0.0)
    assert robot.geometry.radius_mm == 240.0 and robot.dynamics.enabled is False
    assert robot.max_vel_mm_s == 2200.0 and robot.max_rvel_deg_s == pytest.approx(500.0)
    robot.trans_accel_mm_s2 = 123.0
    robot.trans_decel_mm_s2 = 456.0
    robot.rot_accel_deg_s2 = 30.0
    robot.rot_decel_deg_s2 = 40.0
    robot.max_vel_mm_s = 300.0
    assert (robot.trans_accel, robot.trans_decel, robot.move_vel) == (123.0, 456.0, 300.0)
    assert robot.rot_accel_deg_s2 == pytest.approx(30.0)
    assert robot.rot_decel == pytest.approx(math.radians(40.0))
    robot.restore_default_limits()
    assert robot.max_vel_mm_s == 2200.0 and robot.trans_accel_mm_s2 == 300.0
    robot.motors_enabled = True
    robot.set_velocity(200.0)
    robot.motors_enabled = False
    robot.advance(2.0, EMPTY)
    assert robot.velocity[0] == 0.0


def test_eq1_is_discretised_once_per_process_with_one_blas_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """A suite builds a robot per mission: only the first asks LAPACK for the discretisation
    of eq. (1), and it asks with the BLAS pool held to one thread (idle OpenBLAS workers spin
    and take the other core). A changed eq. (1) is a new key and is asked again."""
    import sim_device.robot as robot_module

    calls: list[int] = []

    def expm_counting(m: np.ndarray) -> np.ndarray:
        from threadpoolctl import threadpool_info

        calls.append(max((p["num_threads"] for p in threadpool_info()
                          if p["user_api"] == "blas"), default=1))
        return real_expm(m)

    real_expm = robot_module.expm
    monkeypatch.setattr(robot_module, "expm", expm_counting)
    monkeypatch.setattr(robot_module, "_PHI_CACHE", {})
    for _ in range(3):
        robot = enabled()
        robot.set_rot_velocity(30.0)
        robot.advance(0.5, EMPTY)
    assert calls == [1]
    robot = enabled(dynamics=AngularDynamics(k=50.0, a=10.0, b=50.0))
    robot.set_rot_velocity(30.0)
    robot.advance(0.5, EMPTY)
    assert calls == [1, 1]
