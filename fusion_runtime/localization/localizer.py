"""Sonar Monte Carlo localization for a robot on a map (docs/localization.md).

:class:`SonarLocalizer` is fed the driver's state after each cycle's command. It keeps the
last readings of the sonar in the odometry frame, and after enough travel or turn it moves
the particles by the odometry since the last update, weighs them by the readings, resamples
and re-estimates. What it hands back is the correction the loop applies: the map pose of the
odometry origin, so that the odometry pose carried through it is the localized pose (amcl's
map -> odom transform).

Frames: the map frame (mm, mm, rad) of the particles, and the odometry frame of the current
connection (the driver's x_mm, y_mm, th_unwrapped_rad).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fusion_runtime.config import LocalizationConfig
from fusion_runtime.localization.field import LikelihoodField
from fusion_runtime.localization.motion import MotionNoise, odometry_delta, sample_motion, wrap
from fusion_runtime.localization.particles import (
    Estimate,
    ParticleSet,
    gaussian_poses,
    kld_size,
    uniform_poses,
)
from fusion_runtime.localization.sensor import (
    BeamModel,
    LikelihoodFieldModel,
    SensorModel,
    SonarScan,
)
from fusion_runtime.poses import compose
from p2dx_bridge.params import RobotParams
from p2dx_maps.world import World

__all__ = ["OdometryState", "SonarLocalizer", "compose", "origin_for", "localizer_factory"]

#: the spread (mm, 1 sigma) within which a pose is sure enough to map from
_SURE_STD_MM = 300.0

FloatArray = NDArray[np.float64]
Pose = tuple[float, float, float]

# the weighted mean of a spread wider than this (mm) is no pose: estimate the densest cluster
_CLUSTER_ABOVE_MM = 1000.0
_CLUSTER_CELL_MM = 500.0
# recovery candidates: rounds of perturbing the best twentieth, children each, their spread
_POLISH_ROUNDS = 2
_POLISH_CHILDREN = 4
_POLISH_MM = 120.0
_POLISH_RAD = math.radians(6.0)
_NEAR_HEADING_RAD = math.radians(15.0)  # spread of the near candidates that keep the heading


class OdometryState(Protocol):
    """What the localizer reads of the driver's state (p2dx_bridge.robot_state.RobotState):
    the odometry pose (mm, mm, unwrapped rad), which discs the latest SIP read and every
    disc's latest range (mm; inf = no echo)."""

    x_mm: float
    y_mm: float
    th_unwrapped_rad: float
    last_sonar_numbers: tuple[int, ...]
    ranges_mm: FloatArray


def origin_for(map_pose: Pose, odom_pose: Pose) -> Pose:
    """The map pose of the odometry origin that puts ``odom_pose`` at ``map_pose``."""
    th = float(wrap(map_pose[2] - odom_pose[2]))
    c, s = math.cos(th), math.sin(th)
    return (map_pose[0] - (c * odom_pose[0] - s * odom_pose[1]),
            map_pose[1] - (s * odom_pose[0] + c * odom_pose[1]), th)


class SonarLocalizer:
    """Monte Carlo localization with the sonar ring on ``world``'s lines.

    ``sonar_poses``: each disc's (x mm, y mm, heading deg) on the robot; ``max_range_mm``
    and ``min_range_mm`` its range; ``body_radius_mm``: how far from a line the robot's centre
    can be (where global localization and recovery put particles); ``seed``: the random draws.
    ``clock``: host seconds, to time the updates (wall); ``cpu_clock``: this thread's CPU
    seconds, to time what they cost (the wall time adds whatever else had the CPU).
    """

    source = "mcl"

    @classmethod
    def for_robot(cls, world: World, cfg: LocalizationConfig, params: RobotParams,
                  seed: int = 0) -> SonarLocalizer:
        """A localizer for the robot of ``params`` (its sonar ring, ranges and size)."""
        return cls(world, cfg, [(p.x_mm, p.y_mm, p.th_deg) for p in params.sonar_poses],
                   max_range_mm=params.sonar_max_range_mm,
                   min_range_mm=params.sonar_min_range_mm,
                   body_radius_mm=params.radius_mm, seed=seed)

    def __init__(self, world: World, cfg: LocalizationConfig,
                 sonar_poses: Sequence[tuple[float, float, float]], *,
                 max_range_mm: float = 5000.0, min_range_mm: float = 100.0,
                 body_radius_mm: float = 250.0, seed: int = 0,
                 field: LikelihoodField | None = None,
                 clock: Callable[[], float] = time.perf_counter,
                 cpu_clock: Callable[[], float] = time.thread_time) -> None:
        self.world = world
        self.cfg = cfg
        self.field = field if field is not None else LikelihoodField(
            world, cfg.field_resolution_mm, max_distance_mm=max(4.0 * cfg.sigma_hit_mm, 500.0))
        self.model: SensorModel
        # the likelihood field also scores the recovery's candidates, whatever the model
        self._field_model = LikelihoodFieldModel(self.field, cfg.sigma_hit_mm, cfg.z_hit,
                                                 cfg.z_rand)
        if cfg.model == "beam":
            self.model = BeamModel(world, max_range_mm, min_range_mm, cfg.sigma_hit_mm, cfg.z_hit,
                                   cfg.z_short, cfg.z_max, cfg.z_rand, cfg.lambda_short_per_mm)
        else:
            self.model = self._field_model
        self.noise = MotionNoise(cfg.alpha_rot_rot, cfg.alpha_rot_trans, cfg.alpha_trans_trans,
                                 cfg.alpha_trans_rot)
        self.max_range_mm = max_range_mm
        self.body_radius_mm = body_radius_mm
        self.rng = np.random.default_rng(seed)
        self.clock = clock
        self.cpu_clock = cpu_clock
        mounts = np.array([(x, y, math.radians(th)) for x, y, th in sonar_poses], dtype=float)
        self._mounts = mounts.reshape(-1, 3)
        n = cfg.readings_kept
        # the kept readings in the odometry frame: disc x, y (mm), axis heading (rad), range
        self._readings = np.full((n, 4), np.nan)
        self._next = 0
        self._free: FloatArray | None = None
        self.particles: ParticleSet | None = None
        self.estimate: Estimate | None = None
        self._odom: Pose | None = None  # the odometry pose of the latest observe
        self._odom_at_update: Pose | None = None
        self.origin: Pose = (0.0, 0.0, 0.0)
        self._w_slow = 0.0
        self._w_fast = 0.0
        self._last_sure: Pose | None = None  # the estimate of the last update it trusted
        self._recovering = False  # the last update injected recovery particles
        self.updates = 0
        self.beta = cfg.beam_weight  # the last update's likelihood exponent (tempering)
        self.injected = 0  # random particles added by recovery
        self.update_s: deque[float] = deque(maxlen=2000)
        self.update_cpu_s: deque[float] = deque(maxlen=2000)

    # ------------------------------------------------------------------ starting
    def start(self, pose: Pose, std_xy_mm: float | None = None,
              std_th_rad: float | None = None, n: int | None = None) -> None:
        """Spread the particles around map pose ``pose`` (mm, mm, rad): the configured start
        spread unless given (1 sigma, mm and rad). The odometry is taken as it is at the next
        :meth:`observe`."""
        cfg = self.cfg
        sxy = cfg.start_std_mm if std_xy_mm is None else std_xy_mm
        sth = math.radians(cfg.start_std_deg) if std_th_rad is None else std_th_rad
        poses = gaussian_poses(pose, sxy, sth, n or cfg.particles, self.rng)
        self.free_cells()  # now rather than in the first recovery
        self._restart(ParticleSet(poses))
        self.estimate = Estimate(pose[0], pose[1], pose[2],
                                 ((sxy * sxy, 0.0, 0.0), (0.0, sxy * sxy, 0.0),
                                  (0.0, 0.0, sth * sth)))

    def start_global(self, n: int | None = None) -> None:
        """Spread the particles over the whole free space of the map, any heading."""
        free = self.free_cells()
        if len(free) == 0:
            raise ValueError(f"map {self.world.name!r} has no free space for "
                             f"{self.body_radius_mm:g} mm of body")
        poses = uniform_poses(free, self.field.resolution_mm, n or self.cfg.global_particles,
                              self.rng)
        self._restart(ParticleSet(poses))
        self.estimate = self.particles.estimate() if self.particles is not None else None

    def _restart(self, particles: ParticleSet) -> None:
        self.particles = particles
        self._odom_at_update = None
        self._odom = None
        self._readings[:] = np.nan
        self._w_slow = self._w_fast = 0.0
        self._last_sure = None

    def free_cells(self) -> FloatArray:
        """Where the robot's centre can be: cells at least the body's radius from every line,
        connected to the map's home or dock when it has one (computed once)."""
        if self._free is None:
            seed = next(((p.x_mm, p.y_mm) for p in self.world.places
                         if p.kind in ("RobotHome", "Dock")), None)
            free = self.field.free_cells(self.body_radius_mm, seed)
            if len(free) == 0 and seed is not None:
                free = self.field.free_cells(self.body_radius_mm)
            self._free = free
        return self._free

    # ------------------------------------------------------------------ each cycle
    def observe(self, st: OdometryState) -> Pose | None:
        """Take this SIP's readings; after enough motion, update. Returns the new map pose of
        the odometry origin after an update (and at the first SIP after a start), None
        otherwise."""
        if self.particles is None:
            return None
        odom = (st.x_mm, st.y_mm, st.th_unwrapped_rad)
        self._odom = odom
        self._keep_readings(st, odom)
        if self._odom_at_update is None:
            # the first SIP after a start: the estimate so far becomes the pose
            self._odom_at_update = odom
            if self.estimate is None:
                return None
            self.origin = origin_for(self.estimate.pose, odom)
            return self.origin
        last = self._odom_at_update
        moved = math.hypot(odom[0] - last[0], odom[1] - last[1])
        turned = abs(odom[2] - last[2])
        cfg = self.cfg
        if moved < cfg.update_min_mm and turned < math.radians(cfg.update_min_deg):
            return None
        t0, c0 = self.clock(), self.cpu_clock()
        self._update(odom)
        self.update_s.append(self.clock() - t0)
        self.update_cpu_s.append(self.cpu_clock() - c0)
        return self.origin

    def _keep_readings(self, st: OdometryState, odom: Pose) -> None:
        """The discs of the latest SIP, in the odometry frame, into the ring of readings."""
        numbers = st.last_sonar_numbers
        if not numbers:
            return
        c, s = math.cos(odom[2]), math.sin(odom[2])
        ring = self._readings
        n = len(ring)
        mounts = self._mounts
        ranges = st.ranges_mm
        for i in numbers:
            if i >= len(mounts):
                continue
            mx, my, mth = mounts[i]
            row = ring[self._next]
            row[0] = odom[0] + c * mx - s * my
            row[1] = odom[1] + s * mx + c * my
            row[2] = odom[2] + mth
            row[3] = ranges[i]
            self._next = (self._next + 1) % n

    def scan(self, odom: Pose) -> SonarScan:
        """The kept readings in the robot frame at odometry pose ``odom``."""
        ring = self._readings
        keep = ~np.isnan(ring[:, 3])
        r = ring[keep]
        c, s = math.cos(odom[2]), math.sin(odom[2])
        dx, dy = r[:, 0] - odom[0], r[:, 1] - odom[1]
        return SonarScan(c * dx + s * dy, -s * dx + c * dy, r[:, 2] - odom[2], r[:, 3])

    def _update(self, odom: Pose) -> None:
        """Motion since the last update, the readings, resampling and the new estimate."""
        pset = self.particles
        assert pset is not None and self._odom_at_update is not None
        cfg = self.cfg
        delta = odometry_delta(self._odom_at_update, odom)
        pset.poses = sample_motion(pset.poses, delta, self.noise, self.rng)
        self._odom_at_update = odom
        scan = self.scan(odom)
        echoes = scan.echoes
        if echoes == 0:
            self._settle(odom)
            return
        loglik = self.model.log_likelihood(pset.poses, scan)
        # how well the particles explain the readings, per echo, against how well they did
        # (amcl's w_slow and w_fast, on the per-echo geometric mean so that updates of more
        # or fewer echoes compare)
        quality = float(np.mean(np.exp(loglik / echoes)))
        if self._w_slow == 0.0:
            self._w_slow = self._w_fast = quality
        else:
            self._w_slow += cfg.recovery_alpha_slow * (quality - self._w_slow)
            self._w_fast += cfg.recovery_alpha_fast * (quality - self._w_fast)
        self.beta = pset.tempered(loglik, cfg.beam_weight, cfg.min_ess_ratio * len(pset))
        self.estimate = self._estimate(pset)
        self.origin = origin_for(self.estimate.pose, odom)
        n = len(pset)
        if cfg.kld:
            n = kld_size(pset.bins(cfg.kld_bin_mm, math.radians(cfg.kld_bin_deg)), cfg.kld_err,
                         cfg.kld_z, cfg.min_particles, max(cfg.max_particles, cfg.min_particles))
        pset.resample(n, self.rng)
        # well below the long-term likelihood (a dip of a tenth is the sonar, not a lost
        # robot), or below the least a localized robot shows: some particles come from where
        # the readings fit best, until the likelihood is back to its long-term level
        ratio = 1.0 if self._recovering else cfg.recovery_ratio
        reference = max(ratio * self._w_slow, cfg.recovery_quality)
        inject = min(max(0.0, 1.0 - self._w_fast / reference), cfg.recovery_max_share)
        k = int(inject * n)
        if k > 0:
            if not self._recovering and self._last_sure is not None:
                # it was localized: readings taken before whatever lost it (a kidnap) fit no
                # pose now, and the next updates see only what came after
                self._readings[:] = np.nan
            self._recovering = True
            pset.replace(k, self._recovery_poses(k, scan))
            self.injected += k
        else:
            self._recovering = False
            if self._w_fast >= cfg.recovery_quality:
                # the last pose it was sure of: a lost robot is most likely near it
                self._last_sure = self.estimate.pose
        self.updates += 1

    def _settle(self, odom: Pose) -> None:
        """An update without echoes: the motion only, and the estimate moved with it."""
        assert self.particles is not None
        self.estimate = self._estimate(self.particles)
        self.origin = origin_for(self.estimate.pose, odom)
        self.updates += 1

    def _estimate(self, pset: ParticleSet) -> Estimate:
        """The weighted mean; for a spread wider than a metre (several hypotheses), the mean
        of the cluster of most weight."""
        est = pset.estimate()
        if est.std_xy_mm <= _CLUSTER_ABOVE_MM:
            return est
        p, w = pset.poses, pset.weights
        cell = _CLUSTER_CELL_MM
        ix = np.floor(p[:, 0] / cell).astype(np.int64)
        iy = np.floor(p[:, 1] / cell).astype(np.int64)
        keys, inverse = np.unique(np.column_stack((ix, iy)), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        mass = np.bincount(inverse, weights=w)
        best = keys[int(np.argmax(mass))]
        near = (np.abs(ix - best[0]) <= 1) & (np.abs(iy - best[1]) <= 1)
        sub = ParticleSet(p[near])
        sub.weights = w[near] / w[near].sum()
        return sub.estimate()

    def _recovery_poses(self, k: int, scan: SonarScan) -> FloatArray:
        """``k`` recovery particles: the best fits to ``scan`` among the configured number
        of candidates, a share of them near the estimate and the rest anywhere free (sensor
        resetting: a random particle rarely lands where the robot is, a scored one does)."""
        m = max(self.cfg.recovery_candidates, k)
        candidates = self._random_poses(m)
        score = self._field_model.log_likelihood
        loglik = score(candidates, scan)
        # polish the best few: the peak of the true pose is narrow (an echo's sigma), and a
        # random draw lands near it, not on it
        top = max(1, m // 20)
        for _ in range(_POLISH_ROUNDS):
            keep = np.argpartition(-loglik, top - 1)[:top]
            seeds = np.repeat(candidates[keep], _POLISH_CHILDREN, axis=0)
            seeds[:, 0:2] += self.rng.normal(0.0, _POLISH_MM, (len(seeds), 2))
            seeds[:, 2] = wrap(seeds[:, 2] + self.rng.normal(0.0, _POLISH_RAD, len(seeds)))
            candidates = np.concatenate((candidates, seeds))
            loglik = np.concatenate((loglik, score(seeds, scan)))
        n = len(candidates)
        best = np.argpartition(-loglik, k - 1)[:k] if k < n else np.arange(n)
        return candidates[best]

    def _random_poses(self, k: int) -> FloatArray:
        """Candidate poses: a share near the last pose it was sure of (else the estimate;
        within the recovery radius, any heading), the rest anywhere free."""
        cfg = self.cfg
        free = self.free_cells()
        centre = self._last_sure or (self.estimate.pose if self.estimate is not None else None)
        near_k = int(round(cfg.recovery_near * k)) if centre is not None else 0
        out = uniform_poses(free, self.field.resolution_mm, k, self.rng)
        if near_k > 0 and centre is not None:
            # uniform over the disc, kept where the body fits (rejection: a few draws each)
            radius = cfg.recovery_radius_mm
            m = 4 * near_k
            r = radius * np.sqrt(self.rng.random(m))
            a = self.rng.uniform(-math.pi, math.pi, m)
            xs = centre[0] + r * np.cos(a)
            ys = centre[1] + r * np.sin(a)
            ok = self.field.distance(xs, ys) >= self.body_radius_mm
            got = min(int(ok.sum()), near_k)
            out[:got, 0] = xs[ok][:got]
            out[:got, 1] = ys[ok][:got]
            if self._last_sure is not None:
                # half of them keep about the heading it last knew: a robot pushed or
                # slipping turns less than it moves; the other half any heading
                kept = got // 2
                out[:kept, 2] = wrap(centre[2] + self.rng.normal(0.0, _NEAR_HEADING_RAD, kept))
        return out

    # ------------------------------------------------------------------ the outside
    def set_pose(self, pose: Pose, std_xy_mm: float, std_th_rad: float) -> None:
        """A pose estimate from outside (a user's initial pose): the particles start again
        around map pose ``pose`` with that spread."""
        self.start(pose, std_xy_mm, std_th_rad)

    def odometry_restarted(self, origin: Pose, st: OdometryState,
                           unobserved_mm: float = 0.0) -> None:
        """The odometry started again (a new connection): the robot is now at the map pose
        ``origin`` carries ``st`` to, give or take ``unobserved_mm`` of motion nobody saw.
        The particles keep their spread around that pose, widened by the unobserved motion."""
        pset = self.particles
        if pset is None:
            return
        odom = (st.x_mm, st.y_mm, st.th_unwrapped_rad)
        now = compose(origin, odom)
        est = pset.estimate()
        shift = np.array([now[0] - est.x_mm, now[1] - est.y_mm, 0.0])
        rot = float(wrap(now[2] - est.th_rad))
        p = pset.poses - np.array([est.x_mm, est.y_mm, 0.0])
        c, s = math.cos(rot), math.sin(rot)
        moved = np.column_stack((c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1],
                                 p[:, 2] + rot)) + np.array([est.x_mm, est.y_mm, 0.0]) + shift
        spread = max(unobserved_mm, self.cfg.start_std_mm)
        n = len(moved)
        moved[:, 0] += self.rng.normal(0.0, 1.0, n) * spread
        moved[:, 1] += self.rng.normal(0.0, 1.0, n) * spread
        moved[:, 2] = wrap(moved[:, 2] + self.rng.normal(0.0, 1.0, n)
                           * math.radians(self.cfg.start_std_deg))
        pset.poses = moved
        self._odom_at_update = odom
        self._odom = odom
        self._readings[:] = np.nan
        self.estimate = pset.estimate()
        self.origin = origin

    def cloud(self) -> FloatArray | None:
        """The particles now (N, 3: x mm, y mm, heading rad in the map frame), for a view;
        None before the start."""
        pset = self.particles
        return None if pset is None else pset.poses

    def stats(self) -> dict[str, Any]:
        """What it did: updates, particles now, random particles injected, and the update's
        cost over the last 2000 (host ms): wall median, p99 and max, and this thread's CPU
        median and p99."""

        def ms(samples: deque[float], q: float) -> float:
            times = sorted(samples)
            return times[min(len(times) - 1, int(q * len(times)))] * 1e3 if times else math.nan

        est = self.estimate
        wall, cpu = self.update_s, self.update_cpu_s
        return {"source": self.source, "model": self.cfg.model, "updates": self.updates,
                "particles": len(self.particles) if self.particles is not None else 0,
                "injected": self.injected, "update_ms_p50": ms(wall, 0.5),
                "update_ms_p99": ms(wall, 0.99), "update_ms_max": ms(wall, 1.0),
                "update_cpu_ms_p50": ms(cpu, 0.5), "update_cpu_ms_p99": ms(cpu, 0.99),
                "std_xy_mm": est.std_xy_mm if est is not None else math.nan,
                "std_th_deg": math.degrees(est.std_th_rad) if est is not None else math.nan}

    def sure(self) -> bool:
        """Whether the pose is to be trusted for mapping: an estimate whose spread is within
        ``_SURE_STD_MM`` and no recovery under way (a kidnapped or lost robot is not)."""
        est = self.estimate
        return (est is not None and not self._recovering
                and est.std_xy_mm <= _SURE_STD_MM)

    def covariance(self) -> tuple[float, float, float, float, float, float]:
        """The estimate's covariance as (xx, xy, yy, x th, y th, th th): mm^2, mm rad, rad^2."""
        if self.estimate is None:
            nan = math.nan
            return nan, nan, nan, nan, nan, nan
        c = self.estimate.cov
        return c[0][0], c[0][1], c[1][1], c[0][2], c[1][2], c[2][2]


def localizer_factory(world: World, cfg: LocalizationConfig, start: Pose | None
                      ) -> Callable[[RobotParams], SonarLocalizer]:
    """What a mission or the service calls once the robot's parameters are known: a
    localizer on ``world`` spread around ``start`` (map pose mm, mm, rad), or over the
    whole free space when ``start`` is None (global localization)."""

    def make(params: RobotParams) -> SonarLocalizer:
        loc = SonarLocalizer.for_robot(world, cfg, params, seed=cfg.seed)
        if start is None:
            loc.start_global()
        else:
            loc.start(start)
        return loc

    return make
