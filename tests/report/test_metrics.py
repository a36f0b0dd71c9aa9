"""Table 3 indexes on hand-made trajectories with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.report.metrics import (
    INDEX_KEYS,
    PAPER_IDEAL,
    PAPER_TABLE3,
    MetricsAccumulator,
    compute_metrics,
    ideal_metrics,
    metrics_from_samples,
    smoothness_of_turn,
)


def _accumulate(t, x, y, th, d, period=0.2):
    acc = MetricsAccumulator(period)
    for row in zip(t, x, y, th, d, strict=False):
        acc.add(*(float(v) for v in row))
    return acc.snapshot()


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def test_straight_line_constant_speed():
    t = np.arange(0, 101) * 0.1  # 10 s
    x = 300.0 * t
    y = np.zeros_like(t)
    th = np.zeros_like(t)
    d = np.full_like(t, 800.0)
    d[37] = 412.5
    m = compute_metrics(t, x, y, th, d)
    assert set(m) == set(INDEX_KEYS)
    assert m["safety_mm"] == 412.5
    assert m["travelled_distance_m"] == pytest.approx(3.0, abs=1e-12)
    assert m["elapsed_time_s"] == pytest.approx(10.0, abs=1e-12)
    assert m["average_velocity_mm_s"] == pytest.approx(300.0, abs=1e-9)
    assert m["smoothness_deg"] == 0.0
    assert m["smoothness_cycle_deg"] == 0.0


def test_one_90_degree_turn_resampled_at_0_2_s():
    # 56.6 s = 283 intervals of 0.2 s; a 90 deg turn between 20 s and 23 s at 0.1 s cycles.
    t = np.arange(0, 567) * 0.1
    th = np.clip((t - 20.0) / 3.0, 0.0, 1.0) * (math.pi / 2)
    x = np.cumsum(np.cos(th)) * 30.0
    y = np.cumsum(np.sin(th)) * 30.0
    d = np.full_like(t, 1000.0)
    m = compute_metrics(t, x, y, th, d)
    assert m["smoothness_deg"] == pytest.approx(90.0 / 283, rel=1e-9)
    assert m["smoothness_cycle_deg"] == pytest.approx(90.0 / 566, rel=1e-9)
    assert m["elapsed_time_s"] == pytest.approx(56.6)
    assert _accumulate(t, x, y, th, d) == pytest.approx(m, rel=1e-9, abs=1e-12)


def test_paper_ideal_smoothness_formula():
    assert smoothness_of_turn(90.0, 56.67, 0.2) == pytest.approx(0.31763, abs=1e-5)
    assert round(smoothness_of_turn(90.0, 17000 / 300.0), 2) == PAPER_IDEAL["smoothness_deg"]


def test_circle():
    # One full circle of radius 1 m in 20 s, sampled at 0.1 s, heading tangent.
    n = 200
    t = np.arange(n + 1) * 0.1
    phi = 2 * math.pi * np.arange(n + 1) / n
    x = 1000.0 * np.sin(phi)
    y = 1000.0 * (1 - np.cos(phi))
    th = _wrap(phi)  # wrapped heading crosses +pi once
    d = np.full(n + 1, 700.0)
    m = compute_metrics(t, x, y, th, d)
    chord = 2 * 1000.0 * math.sin(math.pi / n)
    assert m["travelled_distance_m"] == pytest.approx(n * chord / 1000.0, rel=1e-12)
    assert m["smoothness_cycle_deg"] == pytest.approx(360.0 / n, rel=1e-9)
    assert m["smoothness_deg"] == pytest.approx(360.0 / 100, rel=1e-9)
    assert m["average_velocity_mm_s"] == pytest.approx(n * chord / 20.0, rel=1e-12)
    assert _accumulate(t, x, y, th, d) == pytest.approx(m, rel=1e-9, abs=1e-12)


def test_wrap_around_is_not_a_360_jump():
    t = np.array([0.0, 0.2, 0.4, 0.6])
    th = np.array([math.pi - 0.01, -math.pi + 0.01, math.pi - 0.01, -math.pi + 0.03])
    z = np.zeros(4)
    m = compute_metrics(t, z, z, th, z + 500)
    expected = math.degrees(0.02 + 0.02 + 0.04) / 3
    assert m["smoothness_cycle_deg"] == pytest.approx(expected, rel=1e-9)
    assert m["smoothness_deg"] == pytest.approx(expected, rel=1e-9)
    assert _accumulate(t, z, z, th, z + 500)["smoothness_deg"] == pytest.approx(expected)
    # The same headings given continuously (unwrapped) give the same figure.
    m2 = compute_metrics(t, z, z, np.unwrap(th), z + 500)
    assert m2["smoothness_deg"] == pytest.approx(expected, rel=1e-9)


def test_resampling_interpolates_between_irregular_samples():
    # Heading ramps 1 rad/s; samples at irregular times; grid at 0, .2, .4, .6 s.
    t = np.array([0.0, 0.05, 0.33, 0.5, 0.61])
    th = t.copy()
    z = np.zeros_like(t)
    m = compute_metrics(t, z, z, th, z + 1)
    assert m["smoothness_deg"] == pytest.approx(math.degrees(0.2), rel=1e-9)
    assert m["smoothness_cycle_deg"] == pytest.approx(math.degrees(0.61 / 4), rel=1e-9)
    # Period 0.1 s: 6 intervals of 0.1 rad each.
    m01 = compute_metrics(t, z, z, th, z + 1, smoothness_period_s=0.1)
    assert m01["smoothness_deg"] == pytest.approx(math.degrees(0.1), rel=1e-9)


def test_oscillation_counts_every_reversal():
    t = np.arange(0, 11) * 0.2
    th = np.where(np.arange(11) % 2 == 0, 0.0, 0.1)
    z = np.zeros_like(t)
    m = compute_metrics(t, z, z, th, z + 1)
    assert m["smoothness_deg"] == pytest.approx(math.degrees(0.1), rel=1e-9)


def test_accumulator_equals_batch_on_random_walk():
    rng = np.random.default_rng(7)
    n = 500
    t = np.cumsum(rng.uniform(0.05, 0.15, n))
    th = _wrap(np.cumsum(rng.normal(0.0, 0.2, n)))
    x = np.cumsum(rng.normal(0, 20, n))
    y = np.cumsum(rng.normal(0, 20, n))
    d = rng.uniform(150, 3000, n)
    d[::7] = np.nan
    d[::11] = np.inf
    batch = compute_metrics(t, x, y, th, d)
    live = _accumulate(t, x, y, th, d)
    assert live == pytest.approx(batch, rel=1e-9, abs=1e-12)
    assert batch["safety_mm"] == float(np.nanmin(d))
    rows = list(zip(t, x, y, th, d, strict=False))
    assert metrics_from_samples(rows) == pytest.approx(batch, rel=1e-12)


def test_nan_and_inf_do_not_lower_safety_and_empty_is_defined():
    acc = MetricsAccumulator()
    assert acc.snapshot() == {
        "safety_mm": math.inf,
        "average_velocity_mm_s": 0.0,
        "smoothness_deg": 0.0,
        "smoothness_cycle_deg": 0.0,
        "travelled_distance_m": 0.0,
        "elapsed_time_s": 0.0,
    }
    acc.add(0.0, 0.0, 0.0, 0.0, math.nan)
    acc.add(0.1, 10.0, 0.0, 0.0, math.inf)
    assert acc.snapshot()["safety_mm"] == math.inf
    acc.add(0.2, 20.0, 0.0, 0.0, 333.0)
    snap = acc.snapshot()
    assert snap["safety_mm"] == 333.0
    assert snap["average_velocity_mm_s"] == pytest.approx(100.0)
    assert acc.count == 3


def test_time_backwards_is_rejected():
    acc = MetricsAccumulator()
    acc.add(1.0, 0, 0, 0, 1)
    with pytest.raises(ValueError, match="backwards"):
        acc.add(0.5, 0, 0, 0, 1)
    with pytest.raises(ValueError, match="non-decreasing"):
        compute_metrics([0, 1, 0.5], [0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="same length"):
        compute_metrics([0, 1], [0], [0, 0], [0, 0], [1, 1])
    with pytest.raises(ValueError):
        MetricsAccumulator(0.0)


def test_ideal_metrics_reproduce_the_papers_ideal_column():
    # The paper's route: 17 m with one 90° turn at 300 mm/s, 500 mm from the walls.
    ideal = ideal_metrics(17000.0, smoothness_of_turn(90.0, 17000.0 / 300.0), 500.0)
    assert set(ideal) == set(INDEX_KEYS)
    assert ideal["smoothness_cycle_deg"] == pytest.approx(ideal["smoothness_deg"] / 2)
    for key, value in PAPER_IDEAL.items():
        assert round(ideal[key], 2) == value, key


def test_ideal_safety_only_from_a_route():
    ideal = ideal_metrics(8000.0, 0.0)
    assert "safety_mm" not in ideal
    assert ideal["elapsed_time_s"] == pytest.approx(8000.0 / 300.0)
    assert ideal_metrics(8000.0, 0.0, route_clearance_mm=612.5)["safety_mm"] == 612.5


def test_the_papers_average_velocity_is_its_distance_over_time():
    # The paper's own average velocity is distance / time.
    v = PAPER_TABLE3["travelled_distance_m"] * 1000 / PAPER_TABLE3["elapsed_time_s"]
    assert round(v) == 293
