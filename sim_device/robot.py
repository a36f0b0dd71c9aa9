"""Differential-drive robot dynamics for the emulator: accel-limited velocity profiles,
VEL/RVEL/VEL2/HEAD/DHEAD/MOVE setpoints, the angular response w/w_r = k/(s^2+as+b) (paper
eq. 1), footprint collisions with stall, and odometry kept apart from the true pose.
Units inside: mm, mm/s, mm/s^2, rad, rad/s; the setters take deg and deg/s where ARCOS does."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.linalg import expm
from threadpoolctl import threadpool_limits

from p2dx_maps.world import World
from p2dx_records.accel import load

# the free steps of a block in C (sim_device/_steps.c), built by the install if it can; without
# it, or with P2DX_PURE_PYTHON=1 (or P2DX_PYTHON_STEPS=1), the Python loop runs every step, with
# the same bits
STEPS = load("sim_device._steps", alias="P2DX_PYTHON_STEPS")
_free_steps: Callable[..., tuple[Any, ...]] | None = (
    STEPS.module.free_steps if STEPS.module is not None else None)

__all__ = ["STEPS", "RobotGeometry", "MotionLimits", "AngularDynamics", "OdometryError",
           "DiffDriveRobot"]

_NEAR_MOVE_MM = 300.0  # collision broad phase: refresh the nearby segments after this travel
# The block loop's second free test (DiffDriveRobot._clear_of_walls): the clearance query's
# radius, the safety margin kept from the clearance (far above rounding), and how far the body
# must go from a useless anchor before a new clearance is asked for (mm).
_ANCHOR_RADIUS_MM = 600.0
_ANCHOR_MARGIN_MM = 1.0
_ANCHOR_RETRY_MM = 40.0
Pose = tuple[float, float, float]
_Phi = tuple[float, float, float, float, float, float]
# Discretisations of eq. (1) by (a, b, k, dt rounded to 1e-12 s), shared by every robot of the
# process. expm goes through LAPACK, and OpenBLAS keeps its worker threads spinning for a
# while after a call: one new robot per mission, as a suite makes them, had them burn the
# other core for about 0.1 s each time. Asked once per process, with one BLAS thread, they
# never wake.
_PHI_CACHE: dict[tuple[float, float, float, float], _Phi] = {}


@dataclass(frozen=True, slots=True)
class RobotGeometry:
    """Body and wheels (mm). footprint "box": [-rear_mm, front_mm] x [-width_mm/2, +width_mm/2]
    about the wheel axle centre; "circle": radius_mm. track_mm defaults to 2 / DiffConvFactor
    of ARIA's p2dx.p (0.0056), so a host's w = (r - l) / 2 * DiffConv matches the truth."""

    track_mm: float = 2.0 / 0.0056
    footprint: str = "box"
    radius_mm: float = 250.0
    front_mm: float = 210.0
    rear_mm: float = 301.0
    width_mm: float = 425.0


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Initial limits: mm/s, mm/s^2, deg/s, deg/s^2 (changed later by SETV/SETA/...)."""

    max_vel: float = 1500.0
    max_rvel: float = 150.0
    trans_accel: float = 300.0
    trans_decel: float = 300.0
    rot_accel: float = 100.0
    rot_decel: float = 100.0


@dataclass(frozen=True, slots=True)
class AngularDynamics:
    """w/w_r = k/(s^2 + a s + b) with a in 1/s, b and k in 1/s^2 (k = b: unit DC gain);
    enabled False -> w follows the accel-limited w_r directly."""

    enabled: bool = True
    k: float = 100.0
    a: float = 14.0
    b: float = 100.0


@dataclass(frozen=True, slots=True)
class OdometryError:
    """Systematic: measured/true wheel travel per wheel, measured/true track. Random:
    noise_std = std of the relative error of each wheel's travel per step."""

    left_scale: float = 1.0
    right_scale: float = 1.0
    track_scale: float = 1.0
    noise_std: float = 0.0


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _integrate(pose: Pose, dl: float, dr: float, track: float) -> Pose:
    """Pose after the wheels travel dl, dr mm (midpoint heading)."""
    x, y, th = pose
    ds = 0.5 * (dl + dr)
    dth = (dr - dl) / track
    mid = th + 0.5 * dth
    return (x + ds * math.cos(mid), y + ds * math.sin(mid), _wrap(th + dth))


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """One rate-limited step: accel while speeding up in the same direction, else decel."""
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    step = (accel if speeding_up else decel) * dt
    if abs(target - current) <= step:
        return target
    return current + math.copysign(step, target - current)


class DiffDriveRobot:
    """True pose + separate odometry; step(dt_s <= max_step_s) or advance(duration_s)."""

    def __init__(self, geometry: RobotGeometry | None = None,
                 limits: MotionLimits | None = None,
                 dynamics: AngularDynamics | None = None,
                 odometry_error: OdometryError | None = None,
                 pose: Pose = (0.0, 0.0, 0.0), rng: np.random.Generator | None = None,
                 max_step_s: float = 0.01, stop_tolerance_deg: float = 0.1,
                 move_tolerance_mm: float = 0.5, head_gain_1_s: float = 3.0,
                 move_gain_1_s: float = 3.0, radius_mm: float | None = None,
                 max_vel_mm_s: float | None = None, max_rvel_deg_s: float | None = None,
                 angular_dynamics: bool | None = None,
                 odometry_noise: float | None = None) -> None:
        # The trailing keywords are shorthands used by the emulator: they override the
        # matching field of geometry / limits / dynamics / odometry_error.
        geometry = geometry or RobotGeometry()
        if radius_mm is not None:
            geometry = replace(geometry, radius_mm=radius_mm)
        limits = limits or MotionLimits()
        if max_vel_mm_s is not None:
            limits = replace(limits, max_vel=max_vel_mm_s)
        if max_rvel_deg_s is not None:
            limits = replace(limits, max_rvel=max_rvel_deg_s)
        dynamics = dynamics or AngularDynamics()
        if angular_dynamics is not None:
            dynamics = replace(dynamics, enabled=angular_dynamics)
        odometry_error = odometry_error or OdometryError()
        if odometry_noise is not None:
            odometry_error = replace(odometry_error, noise_std=odometry_noise)
        self.geometry = geometry
        if self.geometry.footprint not in ("box", "circle"):
            raise ValueError(f"footprint must be 'box' or 'circle', got {self.geometry.footprint!r}")
        # how far (mm) the body reaches from the axle centre: its farthest corner
        self._reach = math.hypot(max(geometry.front_mm, geometry.rear_mm), 0.5 * geometry.width_mm)
        self.dynamics = dynamics
        self.odometry_error = odometry_error
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.max_step_s = max_step_s
        self._head_tol = math.radians(stop_tolerance_deg)
        self._move_tol = move_tolerance_mm
        # Linear zones near the target keep HEAD/MOVE from limit-cycling through the lag
        # of eq. (1): the sqrt braking profile alone has infinite gain at zero error.
        self._head_gain = head_gain_1_s
        self._move_gain = move_gain_1_s
        self.default_limits = limits
        self.restore_default_limits()
        self._pose: Pose = tuple(float(v) for v in pose)  # type: ignore[assignment]
        self._odom: Pose = (0.0, 0.0, 0.0)
        self._phi_last: tuple[float, _Phi] | None = None
        self._motors_enabled = False
        self.hold = False
        self.jam_forward = False  # forward motion blocked (a box below the sonar): stall bits
        self.collisions = 0
        self.in_contact = False
        self.stall_left = self.stall_right = False
        self.wheel_left_mm_s = self.wheel_right_mm_s = 0.0
        self._near: np.ndarray | None = None
        self._near_xy = (0.0, 0.0)
        self._near_world: World | None = None
        self._free_mm = -math.inf
        # (world, radius mm, (x mm, y mm, heading rad, clearance mm)) of the last clearance_mm
        self._clearance_last: tuple[World, float, tuple[float, float, float, float]] | None = None
        # (world, its C clearance search or None), looked up once per world
        self._clearance_search: tuple[World, Callable[..., float] | None] | None = None
        # (world, x mm, y mm, heading rad, body clearance mm) for the block loop's free test
        self._anchor: tuple[World, float, float, float, float] | None = None
        self._clear_motion()
        self.reset_odometry()

    # ------------------------------------------------------------------ state views
    @property
    def true_pose(self) -> Pose:
        """(x mm, y mm, heading rad) in the world frame."""
        return self._pose

    @property
    def odometry_pose(self) -> Pose:
        """(x mm, y mm, heading rad) in the odometry frame (reset by reset_odometry)."""
        return self._odom

    @property
    def velocity(self) -> tuple[float, float]:
        """Commanded profile: (v mm/s, w rad/s) after limits and angular dynamics."""
        return self._v, self._w_out

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """Measured (encoder) wheel speeds (left, right) mm/s over the last step."""
        return self.wheel_left_mm_s, self.wheel_right_mm_s

    def reset_odometry(self) -> None:
        """SETO / OPEN: odometry pose back to (0, 0, 0)."""
        self._odom = (0.0, 0.0, 0.0)

    def place(self, pose: Pose) -> None:
        """Move the body to ``pose`` (x mm, y mm, heading rad in the world frame) at once,
        telling the odometry nothing: a kidnapped robot. The wheels keep their speeds."""
        self._pose = (float(pose[0]), float(pose[1]), _wrap(float(pose[2])))
        # the caches of the walls near the body hold for the old place only
        self._near = None
        self._near_world = None
        self._free_mm = -math.inf
        self._anchor = None
        self._clearance_last = None

    # ------------------------------------------------------------------ setpoints
    def _clear_motion(self) -> None:
        self._trans_mode, self._rot_mode = "vel", "vel"
        self._v_set = self._w_set = 0.0
        self._move_left = 0.0
        self._head_target = 0.0
        self._v = self._w_r = 0.0
        self._w_state = (0.0, 0.0)  # eq. (1) state: (w rad/s, dw/dt rad/s^2)
        self._w_out = 0.0

    @property
    def motors_enabled(self) -> bool:
        """ENABLE state; assigning False drops the setpoints (the wheels ramp to rest)."""
        return self._motors_enabled

    @motors_enabled.setter
    def motors_enabled(self, enabled: bool) -> None:
        self.set_motors_enabled(enabled)

    def set_motors_enabled(self, enabled: bool) -> None:
        """ENABLE 1/0. Disabling drops the setpoints: the wheels ramp down to rest."""
        self._motors_enabled = bool(enabled)
        if not enabled:
            self._trans_mode, self._rot_mode = "vel", "vel"
            self._v_set = self._w_set = 0.0

    def _accept(self) -> bool:
        return self._motors_enabled

    def set_velocity(self, v_mm_s: float) -> bool:
        """VEL (mm/s); ignored (False) while motors are disabled."""
        if not self._accept():
            return False
        self._leave_wheel_mode()
        self._trans_mode, self._v_set = "vel", float(v_mm_s)
        return True

    def set_rot_velocity(self, w_deg_s: float) -> bool:
        """RVEL (deg/s CCW)."""
        if not self._accept():
            return False
        self._leave_wheel_mode()
        self._rot_mode, self._w_set = "vel", math.radians(w_deg_s)
        return True

    def set_wheels(self, left_mm_s: float, right_mm_s: float) -> bool:
        """VEL2 (mm/s per wheel): overrides translation and rotation setpoints."""
        if not self._accept():
            return False
        self._trans_mode, self._rot_mode = "vel", "wheels"
        self._v_set = 0.5 * (left_mm_s + right_mm_s)
        self._w_set = (right_mm_s - left_mm_s) / self.geometry.track_mm
        return True

    def _leave_wheel_mode(self) -> None:
        if self._rot_mode == "wheels":
            self._rot_mode = "vel"

    def set_heading(self, abs_deg: float) -> bool:
        """HEAD: turn to an absolute odometry heading (deg, any value, taken mod 360)."""
        if not self._accept():
            return False
        self._rot_mode, self._head_target = "head", _wrap(math.radians(abs_deg))
        return True

    def set_delta_heading(self, deg: float) -> bool:
        """DHEAD: turn by deg relative to the current odometry heading."""
        if not self._accept():
            return False
        self._rot_mode, self._head_target = "head", _wrap(self._odom[2] + math.radians(deg))
        return True

    def move(self, distance_mm: float) -> bool:
        """MOVE: drive distance_mm (signed) at up to the move speed, then stop."""
        if not self._accept():
            return False
        self._trans_mode, self._move_left = "move", float(distance_mm)
        return True

    def stop(self) -> None:
        """STOP: decelerate to rest with the decel limits."""
        self._trans_mode, self._rot_mode = "vel", "vel"
        self._v_set = self._w_set = 0.0

    def e_stop(self) -> None:
        """E_STOP: stop at once (maximum deceleration), setpoints zeroed."""
        self._clear_motion()

    # ------------------------------------------------------------------ limits
    def restore_default_limits(self) -> None:
        """CLOSE: speeds and accelerations back to the construction-time limits."""
        lim = self.default_limits
        self.max_vel = self.move_vel = lim.max_vel
        self.max_rvel = self.head_rvel = math.radians(lim.max_rvel)
        self.trans_accel, self.trans_decel = lim.trans_accel, lim.trans_decel
        self.rot_accel = math.radians(lim.rot_accel)
        self.rot_decel = math.radians(lim.rot_decel)

    @property
    def max_vel_mm_s(self) -> float:
        """Maximum (and MOVE) translational speed, mm/s (SETV)."""
        return self.max_vel

    @max_vel_mm_s.setter
    def max_vel_mm_s(self, value: float) -> None:
        self.set_max_vel(value)

    @property
    def max_rvel_deg_s(self) -> float:
        """Maximum (and HEAD) rotational speed, deg/s (SETRV)."""
        return math.degrees(self.max_rvel)

    @max_rvel_deg_s.setter
    def max_rvel_deg_s(self, value: float) -> None:
        self.set_max_rvel(value)

    @property
    def trans_accel_mm_s2(self) -> float:
        return self.trans_accel

    @trans_accel_mm_s2.setter
    def trans_accel_mm_s2(self, value: float) -> None:
        self.trans_accel = abs(float(value))

    @property
    def trans_decel_mm_s2(self) -> float:
        return self.trans_decel

    @trans_decel_mm_s2.setter
    def trans_decel_mm_s2(self, value: float) -> None:
        self.trans_decel = abs(float(value))

    @property
    def rot_accel_deg_s2(self) -> float:
        return math.degrees(self.rot_accel)

    @rot_accel_deg_s2.setter
    def rot_accel_deg_s2(self, value: float) -> None:
        self.rot_accel = math.radians(abs(float(value)))

    @property
    def rot_decel_deg_s2(self) -> float:
        return math.degrees(self.rot_decel)

    @rot_decel_deg_s2.setter
    def rot_decel_deg_s2(self, value: float) -> None:
        self.rot_decel = math.radians(abs(float(value)))

    def set_max_vel(self, mm_s: float) -> None:
        """SETV: maximum and MOVE translational speed (mm/s)."""
        self.max_vel = self.move_vel = abs(float(mm_s))

    def set_max_rvel(self, deg_s: float) -> None:
        """SETRV: maximum and HEAD rotational speed (deg/s)."""
        self.max_rvel = self.head_rvel = math.radians(abs(float(deg_s)))

    def set_trans_accel(self, mm_s2: float) -> None:
        """SETA: positive sets the acceleration, negative the deceleration (mm/s^2)."""
        if mm_s2 > 0:
            self.trans_accel = float(mm_s2)
        elif mm_s2 < 0:
            self.trans_decel = -float(mm_s2)

    def set_rot_accel(self, deg_s2: float) -> None:
        """SETRA: positive sets the rotational acceleration, negative the deceleration."""
        if deg_s2 > 0:
            self.rot_accel = math.radians(deg_s2)
        elif deg_s2 < 0:
            self.rot_decel = math.radians(-deg_s2)

    # ------------------------------------------------------------------ simulation
    def _targets(self) -> tuple[float, float]:
        if not self._motors_enabled or self.hold:
            return 0.0, 0.0
        if self._trans_mode == "move":
            rem = self._move_left
            v_t = 0.0 if abs(rem) < self._move_tol else math.copysign(
                min(self.move_vel, math.sqrt(2.0 * self.trans_decel * abs(rem)),
                    self._move_gain * abs(rem)), rem)
        else:
            v_t = max(-self.max_vel, min(self.max_vel, self._v_set))
        if self._rot_mode == "head":
            err = _wrap(self._head_target - self._odom[2])
            w_t = 0.0 if abs(err) < self._head_tol else math.copysign(
                min(self.head_rvel, math.sqrt(2.0 * self.rot_decel * abs(err)),
                    self._head_gain * abs(err)), err)
        else:
            w_t = max(-self.max_rvel, min(self.max_rvel, self._w_set))
        return v_t, w_t

    def _phi(self, dt: float) -> _Phi:
        """Exact zero-order-hold discretisation of eq. (1) for step dt (cached for the
        process, see ``_PHI_CACHE``): the state matrix rows and the input column,
        (p00, p01, p10, p11, g0, g1)."""
        last = self._phi_last
        if last is not None and last[0] == dt:
            return last[1]
        d = self.dynamics
        key = (d.a, d.b, d.k, round(dt, 12))
        hit = _PHI_CACHE.get(key)
        if hit is None:
            m = np.array([[0.0, 1.0, 0.0], [-d.b, -d.a, d.k], [0.0, 0.0, 0.0]]) * dt
            with threadpool_limits(limits=1, user_api="blas"):
                e = expm(m)
            hit = (float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1]),
                   float(e[0, 2]), float(e[1, 2]))
            _PHI_CACHE[key] = hit
        self._phi_last = (dt, hit)
        return hit

    def clearance_mm(self, world: World, radius_mm: float = 2000.0) -> float:
        """Least distance (mm) from the robot's body at its true pose to any solid of the world;
        0 in contact, ``inf`` when nothing is within ``radius_mm``."""
        g = self.geometry
        x, y, th = self.true_pose
        if g.footprint == "circle":
            idx = world.nearby(x, y, radius_mm + g.radius_mm)
            if len(idx) == 0:
                return math.inf
            d = float(world.distances_to(np.array([[x, y]]), idx).min())
            return max(0.0, d - g.radius_mm)
        # The previous answer bounds this one: no point of the body moved farther than the
        # axle's travel plus the turn times the body's reach. The bound only sizes the search.
        guess = None
        last = self._clearance_last
        search = self._clearance_search
        if search is None or search[0] is not world:
            search = self._clearance_search = (world, world.clearance_search())
        if last is not None and last[0] is world and last[1] == radius_mm:
            lx, ly, lth, d = last[2]
            if (lx, ly, lth) == (x, y, th):
                return d
            if search[1] is None:  # the C search needs no first ring
                guess = d + math.hypot(x - lx, y - ly) + self._reach * abs(_wrap(th - lth))
        if search[1] is not None:  # World.box_clearance's C call, without its wrapper
            reach = self._reach
            d = search[1](x, y, th, g.front_mm, g.rear_mm, 0.5 * g.width_mm, reach,
                          radius_mm + reach)
        else:
            d = world.box_clearance(x, y, th, g.front_mm, g.rear_mm, 0.5 * g.width_mm,
                                    radius_mm, guess_mm=guess)
        self._clearance_last = (world, radius_mm, (x, y, th, d))
        return d

    def _collides(self, world: World, pose: Pose) -> bool:
        g = self.geometry
        if g.footprint == "circle":
            return world.collides_circle(pose[0], pose[1], g.radius_mm)
        # Broad phase: only segments near the robot, refreshed after it moved a little; and no
        # test at all while the whole footprint (within ``reach`` of the pose) stays inside the
        # free disc around the refresh point.
        moved = math.hypot(pose[0] - self._near_xy[0], pose[1] - self._near_xy[1])
        if self._near_world is not world or self._near is None or moved > _NEAR_MOVE_MM:
            reach = self._reach
            self._near = world.nearby(pose[0], pose[1], reach + 2.0 * _NEAR_MOVE_MM)
            self._near_xy = (pose[0], pose[1])
            self._near_world = world
            d = world.distances_to(np.array([self._near_xy]), self._near)[0]
            self._free_mm = (float(d.min()) if len(d) else math.inf) - reach
            moved = 0.0
        if moved < self._free_mm:
            return False
        return world.collides_box(pose[0], pose[1], pose[2], g.front_mm, g.rear_mm,
                                  0.5 * g.width_mm, self._near)

    def _realise(self, world: World, ds: float, dth: float
                 ) -> tuple[float, float, bool, Pose | None]:
        """Largest collision-free part of the motion: (ds, dth, blocked, the pose reached
        when the whole motion is free, else None)."""
        track = self.geometry.track_mm
        half = 0.5 * dth * track
        whole = _integrate(self._pose, ds - half, ds + half, track)
        if not self._collides(world, whole):
            return ds, dth, False, whole
        if dth != 0.0 and self._collides(world, _integrate(self._pose, -half, half, track)):
            dth, half = 0.0, 0.0
        lo, hi = 0.0, 1.0
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            f = mid * ds
            if self._collides(world, _integrate(self._pose, f - half, f + half, track)):
                hi = mid
            else:
                lo = mid
        return lo * ds, dth, True, None

    def step(self, dt_s: float, world: World) -> None:
        """Advance dt_s (0 < dt_s <= max_step_s) seconds against world."""
        if not 0.0 < dt_s <= self.max_step_s + 1e-12:
            raise ValueError(f"step dt_s must be in (0, {self.max_step_s}], got {dt_s}")
        v_t, w_t = self._targets()
        self._v = _ramp(self._v, v_t, self.trans_accel, self.trans_decel, dt_s)
        self._w_r = _ramp(self._w_r, w_t, self.rot_accel, self.rot_decel, dt_s)
        if self.dynamics.enabled:
            p00, p01, p10, p11, g0, g1 = self._phi(dt_s)
            w0, w1 = self._w_state
            wr = self._w_r
            self._w_state = (p00 * w0 + p01 * w1 + g0 * wr, p10 * w0 + p11 * w1 + g1 * wr)
            self._w_out = self._w_state[0]
        else:
            self._w_out = self._w_r
        ds, dth, blocked, reached = self._realise(world, self._v * dt_s, self._w_out * dt_s)
        jammed = self.jam_forward and ds > 0.0
        if jammed:
            ds = 0.0
            self._v = 0.0  # the wheels do not turn: a reverse command starts from rest
            reached = None
        track = self.geometry.track_mm
        dl, dr = ds - 0.5 * dth * track, ds + 0.5 * dth * track
        # the same wheel travels as _realise's free motion: its pose is this step's pose
        self._pose = reached if reached is not None else _integrate(self._pose, dl, dr, track)
        pushing = blocked and (abs(self._v) > 1e-9 or abs(self._w_out) > 1e-9)
        self.stall_left = self.stall_right = pushing or jammed
        if pushing and not self.in_contact:
            self.collisions += 1
        self.in_contact = pushing
        oe = self.odometry_error
        ml, mr = dl * oe.left_scale, dr * oe.right_scale
        if oe.noise_std > 0.0 and (dl != 0.0 or dr != 0.0):
            # drawn only while the wheels turn (the error scales the travel): an idle robot
            # leaves the generator alone, so a run does not depend on how long it idled
            nl, nr = self._rng.normal(0.0, oe.noise_std, 2)
            ml, mr = ml * (1.0 + nl), mr * (1.0 + nr)
        self._odom = _integrate(self._odom, ml, mr, track * oe.track_scale)
        if self._trans_mode == "move":
            self._move_left -= 0.5 * (ml + mr)
        self.wheel_left_mm_s, self.wheel_right_mm_s = ml / dt_s, mr / dt_s

    def advance(self, duration_s: float, world: World) -> None:
        """Advance duration_s seconds in equal sub-steps of at most max_step_s."""
        if duration_s <= 0.0:
            return
        if duration_s <= self.max_step_s:  # one sub-step: the emulator's every physics step
            self.step(duration_s, world)
            return
        n = max(1, math.ceil(duration_s / self.max_step_s - 1e-9))
        dt = duration_s / n
        for _ in range(n):
            self.step(dt, world)

    def advance_steps(self, n: int, dt_s: float, world: World) -> list[Pose]:
        """n steps of dt_s seconds, as n calls of :meth:`step` would make them (the same
        float operations in the same order, so the same bits); returns the true pose after
        each step (x mm, y mm, heading rad).

        With constant targets the loop is inlined: the ramps, eq. (1) and both integrations
        run on local floats, and a step whose end pose stays inside the broad phase's free
        disc (so no segment can touch the body, see :meth:`_collides`) needs no collision
        test. Any other step (near a wall, a refresh of the nearby segments) is handed to
        :meth:`step` from the state before it."""
        poses: list[Pose] = []
        if n <= 0:
            return poses
        # the inlined loop needs constant targets (no MOVE, no HEAD), no wheel jam, a box body
        if (self._trans_mode != "vel" or self._rot_mode == "head" or self.jam_forward
                or self.geometry.footprint != "box"):
            for _ in range(n):
                self.step(dt_s, world)
                poses.append(self._pose)
            return poses
        v_t, w_t = self._targets()
        ta, td, ra, rd = self.trans_accel, self.trans_decel, self.rot_accel, self.rot_decel
        dyn = self.dynamics.enabled
        p00, p01, p10, p11, g0, g1 = self._phi(dt_s) if dyn else (0.0,) * 6
        track = self.geometry.track_mm
        oe = self.odometry_error
        ls, rs, otrack, noise = oe.left_scale, oe.right_scale, track * oe.track_scale, oe.noise_std
        normal = self._rng.normal
        cos, sin, hypot, tau, pi = math.cos, math.sin, math.hypot, 2.0 * math.pi, math.pi
        v, w_r, (w0, w1), w_out = self._v, self._w_r, self._w_state, self._w_out
        x, y, th = self._pose
        ox, oy, oth = self._odom
        # the free steps in C when the extension is built: the same steps, the same bits
        kernel = _free_steps if noise == 0.0 else None
        reach = self._reach
        i = 0
        while i < n:
            if kernel is not None:
                near_ok = self._near_world is world and self._near is not None
                anchor = self._anchor
                anchor_ok = anchor is not None and anchor[0] is world
                _, ax, ay, ath, aclear = anchor if anchor is not None else (None, 0.0, 0.0, 0.0,
                                                                             0.0)
                done, v, w_r, w0, w1, w_out, x, y, th, ox, oy, oth, wl, wr = kernel(
                    n - i, dt_s, v, w_r, w0, w1, w_out, x, y, th, ox, oy, oth, v_t, w_t, ta, td,
                    ra, rd, dyn, p00, p01, p10, p11, g0, g1, track, ls, rs, otrack, near_ok,
                    self._near_xy[0], self._near_xy[1], _NEAR_MOVE_MM, self._free_mm, anchor_ok,
                    ax, ay, ath, aclear, reach, _ANCHOR_MARGIN_MM, poses)
                if done:
                    i += done
                    self.stall_left = self.stall_right = False
                    self.in_contact = False
                    self.wheel_left_mm_s, self.wheel_right_mm_s = wl, wr
                    if i >= n:
                        break
            # one step in Python: the kernel's first step that needs more than its free tests
            # (or every step without the kernel)
            i += 1
            # _ramp, inlined: translation then rotation
            up = v * v_t >= 0.0 and abs(v_t) > abs(v)
            step = (ta if up else td) * dt_s
            nv = v_t if abs(v_t - v) <= step else v + math.copysign(step, v_t - v)
            up = w_r * w_t >= 0.0 and abs(w_t) > abs(w_r)
            step = (ra if up else rd) * dt_s
            nwr = w_t if abs(w_t - w_r) <= step else w_r + math.copysign(step, w_t - w_r)
            if dyn:
                nw0, nw1 = p00 * w0 + p01 * w1 + g0 * nwr, p10 * w0 + p11 * w1 + g1 * nwr
                nwo = nw0
            else:
                nw0, nw1, nwo = w0, w1, nwr
            ds, dth = nv * dt_s, nwo * dt_s
            half = 0.5 * dth * track
            dl, dr = ds - half, ds + half
            ds_mid = 0.5 * (dl + dr)
            dth_w = (dr - dl) / track
            mid = th + 0.5 * dth_w
            nx, ny = x + ds_mid * cos(mid), y + ds_mid * sin(mid)
            nth = (th + dth_w + pi) % tau - pi
            moved = hypot(nx - self._near_xy[0], ny - self._near_xy[1])
            if ((self._near_world is not world or self._near is None or moved > _NEAR_MOVE_MM
                    or not moved < self._free_mm)
                    and not self._clear_of_walls(world, (x, y, th), (nx, ny, nth))):
                # a refresh of the nearby segments or a possible contact: the full step, from
                # the state before it
                self._write_block_state(v, w_r, w0, w1, w_out, (x, y, th), (ox, oy, oth))
                self.step(dt_s, world)
                poses.append(self._pose)
                v, w_r, (w0, w1), w_out = self._v, self._w_r, self._w_state, self._w_out
                x, y, th = self._pose
                ox, oy, oth = self._odom
                continue
            v, w_r, w0, w1, w_out = nv, nwr, nw0, nw1, nwo
            x, y, th = nx, ny, nth
            poses.append((x, y, th))
            ml, mr = dl * ls, dr * rs
            if noise > 0.0 and (dl != 0.0 or dr != 0.0):
                nl, nr = normal(0.0, noise, 2)
                ml, mr = ml * (1.0 + nl), mr * (1.0 + nr)
            # _integrate of the odometry pose, inlined
            ods = 0.5 * (ml + mr)
            odth = (mr - ml) / otrack
            omid = oth + 0.5 * odth
            ox, oy, oth = ox + ods * cos(omid), oy + ods * sin(omid), (oth + odth + pi) % tau - pi
            self.stall_left = self.stall_right = False
            self.in_contact = False
            self.wheel_left_mm_s, self.wheel_right_mm_s = ml / dt_s, mr / dt_s
        self._write_block_state(v, w_r, w0, w1, w_out, (x, y, th), (ox, oy, oth))
        return poses

    def _clear_of_walls(self, world: World, before: Pose, after: Pose) -> bool:
        """True when the body at ``after`` provably touches nothing, from the body's clearance
        at an anchor pose: no point of the body is farther from where it was at the anchor
        than the axle's travel plus the turn times the body's reach. The anchor moves to
        ``before`` (a clearance query) once the body has gone its clearance from it, or
        ``_ANCHOR_RETRY_MM`` when that is less: close to a wall the steps test instead."""
        g = self.geometry
        reach = self._reach
        anchor = self._anchor
        if anchor is not None and anchor[0] is world:
            _, ax, ay, ath, clear = anchor
            went = math.hypot(after[0] - ax, after[1] - ay) + reach * abs(_wrap(after[2] - ath))
            if went < clear - _ANCHOR_MARGIN_MM:
                return True
            if went < max(clear, _ANCHOR_RETRY_MM):
                return False
        x, y, th = before
        last = self._clearance_last
        if last is not None and last[0] is world and last[2][:3] == before:
            # the truth row's clearance (clearance_mm) was taken at this very pose
            clear = min(last[2][3], last[1])
        else:
            clear = world.box_clearance(x, y, th, g.front_mm, g.rear_mm, 0.5 * g.width_mm,
                                        _ANCHOR_RADIUS_MM)
            # nothing within the search radius: the body is at least that far from everything
            clear = min(clear, _ANCHOR_RADIUS_MM)
        self._anchor = (world, x, y, th, clear)
        went = math.hypot(after[0] - x, after[1] - y) + reach * abs(_wrap(after[2] - th))
        return went < clear - _ANCHOR_MARGIN_MM

    def _write_block_state(self, v: float, w_r: float, w0: float, w1: float, w_out: float,
                           pose: Pose, odom: Pose) -> None:
        """Store the loop state of :meth:`advance_steps` back in the robot."""
        self._v, self._w_r, self._w_state, self._w_out = v, w_r, (w0, w1), w_out
        self._pose, self._odom = pose, odom
