"""Lyapunov matrix, ultimate bound of eq. (24) and the error dynamics of eq. (12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_runtime.fusion.stability import (
    error_matrix,
    fused_error_variance,
    lyapunov_P,
    simulate_error_dynamics,
    ultimate_bound,
)

GAINS = [(4.0, 3.0), (1.0, 1.0), (25.0, 10.0), (0.3, 0.2), (100.0, 1.0)]


@pytest.mark.parametrize(("kp", "kd"), GAINS)
def test_P_solves_lyapunov_equation_and_is_spd(kp, kd):
    A = error_matrix(kp, kd)
    for Q in (np.eye(2), np.array([[2.0, 0.5], [0.5, 1.0]])):
        P = lyapunov_P(kp, kd, Q)
        assert np.array_equal(P, P.T)
        assert np.max(np.abs(A.T @ P + P @ A + Q)) < 1e-12 * max(1.0, np.max(np.abs(P)))
        assert np.linalg.eigvalsh(P)[0] > 0.0


def test_P_closed_form_for_identity_Q():
    kp, kd = 4.0, 3.0
    P = lyapunov_P(kp, kd)
    # p12 = 1/(2kp); p22 = (1/kp + 1)/(2kd); p11 = kd p12 + kp p22
    p12 = 1 / (2 * kp)
    p22 = (p12 * 2 + 1) / (2 * kd)
    p11 = kd * p12 + kp * p22
    np.testing.assert_allclose(P, [[p11, p12], [p12, p22]], rtol=1e-14)


def test_invalid_inputs_are_rejected():
    with pytest.raises(ValueError, match="kp and kd"):
        lyapunov_P(0.0, 1.0)
    with pytest.raises(ValueError, match="symmetric"):
        lyapunov_P(1.0, 1.0, [[1.0, 0.2], [0.0, 1.0]])
    with pytest.raises(ValueError, match="positive definite"):
        lyapunov_P(1.0, 1.0, [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ValueError, match="theta"):
        ultimate_bound(1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="delta_eta_max"):
        ultimate_bound(1.0, 1.0, 0.5, -1.0)
    with pytest.raises(ValueError, match="x0"):
        simulate_error_dynamics(1.0, 1.0, lambda t: 0.0, [0.0, 0.0, 0.0], 1.0, 0.1)


def test_bound_values_for_known_case():
    r = ultimate_bound(4.0, 3.0, 0.5, 1.0)
    lmin, lmax = np.linalg.eigvalsh(r.P)
    assert r.lambda_min_Q == pytest.approx(1.0)
    assert r.lambda_max_P == pytest.approx(lmax) and r.lambda_min_P == pytest.approx(lmin)
    assert r.mu == pytest.approx(2 * lmax * 1.0 / (1.0 * 0.5))
    assert r.b == pytest.approx(math.sqrt(lmax / lmin) * r.mu)
    assert r.b_printed == pytest.approx(2 * lmax / 1.0 * math.sqrt(lmax / lmin * 1.0 / 0.5))


def test_standard_bound_is_linear_printed_is_not():
    r1 = ultimate_bound(4.0, 3.0, 0.5, 1.0)
    r100 = ultimate_bound(4.0, 3.0, 0.5, 100.0)
    assert r100.b == pytest.approx(100.0 * r1.b, rel=1e-12)
    assert r100.b_printed == pytest.approx(10.0 * r1.b_printed, rel=1e-12)


def _bounded_disturbance(D: float, seed: int, t_end: float, hold: float = 0.05):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(-1.0, 1.0, int(t_end / hold) + 2)

    def d(t: float) -> float:
        return D * (0.5 * math.sin(2.0 * t) + 0.5 * noise[int(t / hold)])

    return d


@pytest.mark.parametrize(("kp", "kd"), GAINS[:4])
def test_bounded_disturbance_ends_inside_ultimate_bound(kp, kd):
    D = 2.0
    t_end = 60.0
    dist = _bounded_disturbance(D, 3, t_end)
    t, x = simulate_error_dynamics(kp, kd, dist, [5.0, -3.0], t_end, 0.01)
    r = ultimate_bound(kp, kd, 0.5, D)
    norm = np.linalg.norm(x, axis=1)
    after = norm[t >= 40.0]
    assert after.max() <= r.b
    assert after.max() > 0.0  # the disturbance keeps it moving


def test_printed_formula_is_not_a_bound_for_large_disturbances():
    # By linearity ||x|| grows like D while eq. (24) as printed grows like sqrt(D).
    kp, kd, D = 4.0, 3.0, 1e8
    t, x = simulate_error_dynamics(kp, kd, lambda tt: D, [0.0, 0.0], 20.0, 0.01)
    r = ultimate_bound(kp, kd, 0.5, D)
    final = float(np.linalg.norm(x[-1]))
    assert final == pytest.approx(D / kp, rel=1e-6)  # steady state of a constant input
    assert final > r.b_printed
    assert final <= r.b


def test_no_disturbance_converges_to_zero():
    t, x = simulate_error_dynamics(4.0, 3.0, lambda tt: 0.0, [10.0, 5.0], 30.0, 0.01)
    assert t[0] == 0.0 and t[-1] == pytest.approx(30.0)
    assert x.shape == (t.shape[0], 2)
    assert np.linalg.norm(x[-1]) < 1e-8
    assert ultimate_bound(4.0, 3.0, 0.5, 0.0).b == 0.0


def test_rk4_matches_analytic_solution():
    # kp=4, kd=5: roots -1 and -4. x0 = [1, 0]: w(t) = (4 e^-t - e^-4t)/3.
    t, x = simulate_error_dynamics(4.0, 5.0, lambda tt: 0.0, [1.0, 0.0], 5.0, 0.001)
    exact = (4 * np.exp(-t) - np.exp(-4 * t)) / 3
    assert np.max(np.abs(x[:, 0] - exact)) < 1e-10


def test_fused_error_variance():
    assert fused_error_variance([4.0, 4.0]) == pytest.approx(2.0)
    assert fused_error_variance([1.0, 2.0, 2.0]) == pytest.approx(0.5)
    assert fused_error_variance([3.0, math.inf]) == 3.0
    assert fused_error_variance([math.inf, math.inf]) == math.inf
    assert fused_error_variance([]) == math.inf
    vs = [0.7, 2.5, 9.0, 0.9]
    assert fused_error_variance(vs) < min(vs)
    with pytest.raises(ValueError, match="> 0"):
        fused_error_variance([1.0, 0.0])
    with pytest.raises(ValueError):
        fused_error_variance([math.nan])
