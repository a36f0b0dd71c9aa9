"""The particle filter's parts against geometry and arithmetic worked out by hand: the
distance field of a known wall, the odometry motion model, low-variance resampling, the KLD
bound, the estimate, tempering, and the readings carried into the robot frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.config import LocalizationConfig
from fusion_runtime.localization import SonarLocalizer, compose, origin_for
from fusion_runtime.localization.field import LikelihoodField
from fusion_runtime.localization.motion import MotionNoise, odometry_delta, sample_motion
from fusion_runtime.localization.particles import (
    ParticleSet,
    kld_size,
    low_variance_indices,
)
from fusion_runtime.localization.sensor import LikelihoodFieldModel, SonarScan
from p2dx_maps.world import World

ONE_WALL = World("one wall", np.array([[0.0, 0.0, 4000.0, 0.0]]), np.zeros((0, 4)))


def test_the_field_is_the_distance_to_the_wall_within_a_cell() -> None:
    field = LikelihoodField(ONE_WALL, resolution_mm=50.0, max_distance_mm=1000.0)
    ys = np.array([0.0, 120.0, 400.0, 730.0])
    d = field.distance(np.full(4, 2000.0), ys)
    assert d == pytest.approx(ys, abs=50.0)
    # past the cap, beyond the grid, and nan all read as the cap
    far = field.distance(np.array([2000.0, 1e7, math.nan]), np.array([1500.0, 0.0, 0.0]))
    assert far.tolist() == [1000.0, 1000.0, 1000.0]


def test_free_cells_keep_the_body_off_the_wall() -> None:
    field = LikelihoodField(ONE_WALL, resolution_mm=50.0, max_distance_mm=1000.0)
    free = field.free_cells(300.0)
    assert len(free) > 0
    assert np.all(field.distance(free[:, 0], free[:, 1]) >= 300.0)


@pytest.mark.parametrize("after", [(1000.0, 0.0, 0.0), (300.0, 400.0, 1.0),
                                   (-500.0, 0.0, 0.0), (0.0, 0.0, -2.5), (-200.0, -50.0, 3.0)])
def test_the_motion_delta_carries_a_particle_where_the_odometry_went(
        after: tuple[float, float, float]) -> None:
    before = (100.0, -200.0, 0.3)
    delta = odometry_delta(before, compose(before, after))
    moved = sample_motion(np.array([before]), delta, MotionNoise(0.0, 0.0, 0.0, 0.0),
                          np.random.default_rng(0))[0]
    want = compose(before, after)
    assert moved[:2] == pytest.approx(want[:2], abs=1e-6)
    assert math.remainder(moved[2] - want[2], math.tau) == pytest.approx(0.0, abs=1e-9)
    # backwards is a negative translation, not two half turns
    if after[0] < 0 and abs(after[1]) < abs(after[0]):
        assert delta.trans < 0 and abs(delta.rot1) < math.pi / 2


def test_motion_noise_grows_with_the_distance_driven() -> None:
    rng = np.random.default_rng(1)
    start = np.zeros((4000, 3))
    noise = MotionNoise(0.0, 0.0, 0.05, 0.0)
    short = sample_motion(start, odometry_delta((0, 0, 0), (100.0, 0, 0)), noise, rng)
    long = sample_motion(start, odometry_delta((0, 0, 0), (1000.0, 0, 0)), noise, rng)
    assert short[:, 0].std() == pytest.approx(5.0, rel=0.1)  # 5 % of 100 mm
    assert long[:, 0].std() == pytest.approx(50.0, rel=0.1)


def test_low_variance_resampling_draws_in_proportion_to_the_weights() -> None:
    w = np.array([0.5, 0.25, 0.125, 0.125])
    idx = low_variance_indices(w, 800, np.random.default_rng(3))
    counts = np.bincount(idx, minlength=4)
    # one comb: every count is within one of n w
    assert np.all(np.abs(counts - 800 * w) <= 1)


def test_the_kld_bound_grows_with_the_bins_and_stays_in_its_limits() -> None:
    sizes = [kld_size(k, 0.01, 2.33, 100, 5000) for k in (1, 2, 10, 50, 200, 10_000)]
    assert sizes[0] == 100 and sizes[-1] == 5000
    assert sizes == sorted(sizes)
    # Fox's bound for 50 bins, err 0.01, z 2.33, by hand: 49/0.02 (1 - a + sqrt(a) z)^3
    a = 2.0 / (9.0 * 49)
    assert kld_size(50, 0.01, 2.33, 1, 100_000) == math.ceil(
        49 / 0.02 * (1 - a + math.sqrt(a) * 2.33) ** 3)


def test_the_estimate_averages_headings_across_the_half_turn() -> None:
    poses = np.array([[0.0, 0.0, math.pi - 0.1], [100.0, 0.0, -math.pi + 0.1]])
    est = ParticleSet(poses).estimate()
    assert (est.x_mm, est.y_mm) == pytest.approx((50.0, 0.0))
    assert abs(abs(est.th_rad) - math.pi) < 1e-9
    assert est.cov[2][2] == pytest.approx(0.01, rel=1e-6)
    assert est.cov[0][0] == pytest.approx(2500.0)


def test_tempering_keeps_an_effective_sample_a_sharp_scan_would_destroy() -> None:
    pset = ParticleSet(np.zeros((1000, 3)))
    loglik = np.linspace(0.0, -400.0, 1000)  # one particle far ahead of the rest
    beta = pset.tempered(loglik, 1.0, 100.0)
    assert beta < 1.0
    assert pset.effective_size >= 100.0 * 0.99
    flat = ParticleSet(np.zeros((1000, 3)))
    assert flat.tempered(np.zeros(1000), 0.5, 100.0) == 0.5  # nothing to temper


def test_the_field_model_prefers_the_pose_the_echoes_were_taken_from() -> None:
    field = LikelihoodField(ONE_WALL, resolution_mm=25.0, max_distance_mm=1000.0)
    model = LikelihoodFieldModel(field, 100.0, 0.85, 0.15)
    # a disc at the centre looking at the wall 500 mm to the right (heading -90 deg)
    scan = SonarScan(np.zeros(1), np.zeros(1), np.array([-math.pi / 2]), np.array([500.0]))
    poses = np.array([[2000.0, 500.0, 0.0], [2000.0, 800.0, 0.0], [2000.0, 500.0, 1.0]])
    ll = model.log_likelihood(poses, scan)
    assert ll[0] > ll[1] and ll[0] > ll[2]
    assert ll[0] == pytest.approx(0.0, abs=0.05)
    # no echo says nothing
    silent = SonarScan(np.zeros(1), np.zeros(1), np.zeros(1), np.array([math.inf]))
    assert model.log_likelihood(poses, silent).tolist() == [0.0, 0.0, 0.0]


def test_the_origin_puts_the_odometry_pose_at_the_map_pose() -> None:
    odom = (1200.0, -300.0, 0.7)
    target = (-5000.0, 2500.0, -2.0)
    origin = origin_for(target, odom)
    got = compose(origin, odom)
    assert got[:2] == pytest.approx(target[:2], abs=1e-9)
    assert math.remainder(got[2] - target[2], math.tau) == pytest.approx(0.0, abs=1e-12)


class _State:
    """The few fields of a RobotState the localizer reads."""

    def __init__(self, pose: tuple[float, float, float], numbers: tuple[int, ...],
                 ranges: list[float]) -> None:
        self.x_mm, self.y_mm, self.th_unwrapped_rad = pose
        self.last_sonar_numbers = numbers
        self.ranges_mm = np.array(ranges)


def test_readings_are_kept_in_the_odometry_frame_and_read_back_in_the_robot_frame() -> None:
    loc = SonarLocalizer(ONE_WALL, LocalizationConfig(), [(100.0, 0.0, 0.0), (0.0, 50.0, 90.0)])
    loc.start((2000.0, 1000.0, 0.0))
    loc.observe(_State((0.0, 0.0, 0.0), (0, 1), [700.0, math.inf]))
    # the robot moved 50 mm forward and turned 90 degrees left since
    scan = loc.scan((50.0, 0.0, math.pi / 2))
    assert len(scan) == 2
    # disc 0 was at (100, 0) odometry, now (0, -50) robot frame looking at -90 deg
    assert (scan.x_mm[0], scan.y_mm[0]) == pytest.approx((0.0, -50.0), abs=1e-9)
    assert scan.th_rad[0] == pytest.approx(-math.pi / 2)
    assert scan.range_mm.tolist()[0] == 700.0 and math.isinf(scan.range_mm[1])


def test_settings_refuse_a_minimum_above_the_maximum() -> None:
    with pytest.raises(ValueError, match="min_particles"):
        LocalizationConfig(min_particles=600, max_particles=500)
