"""Section III.A of the paper: Lyapunov matrix, ultimate bound (eq. 13-24) and error dynamics.

The error x = [ω̃, dω̃/dt] (deg/s, deg/s²) of the fused inverse-dynamics loop obeys
ẋ = A x + [0, Δη̂]ᵀ with A = [[0, 1], [-kp, -kd]] (eq. 12-13). See docs/stability.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BoundResult",
    "error_matrix",
    "lyapunov_P",
    "ultimate_bound",
    "simulate_error_dynamics",
    "fused_error_variance",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class BoundResult:
    """Ultimate bound of eq. (13) and the quantities it is built from.

    ``b`` is the dimensionally consistent bound (Khalil, Thm 4.18):
    b = sqrt(λmax(P)/λmin(P)) · 2 λmax(P) |Δη̂| / (θ λmin(Q)), same unit as ‖x‖.
    ``b_printed`` is eq. (24) exactly as printed in the paper (scales with sqrt|Δη̂|).
    ``mu`` is the radius of eq. (23) outside which V̇ ≤ -(1-θ) λmin(Q) ‖x‖².
    """

    P: FloatArray
    Q: FloatArray
    lambda_min_Q: float
    lambda_max_P: float
    lambda_min_P: float
    mu: float
    b: float
    b_printed: float


def error_matrix(kp: float, kd: float) -> FloatArray:
    """A of eq. (13) for gains kp (1/s²) and kd (1/s), both > 0.

    Raises:
        ValueError: if a gain is not strictly positive.
    """
    if not (kp > 0.0 and kd > 0.0):
        raise ValueError(f"kp and kd must be > 0, got kp={kp}, kd={kd}")
    return np.array([[0.0, 1.0], [-kp, -kd]])


def _check_Q(Q: ArrayLike | None) -> FloatArray:
    q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    if q.shape != (2, 2):
        raise ValueError(f"Q must be 2x2, got shape {q.shape}")
    if not np.allclose(q, q.T, rtol=0.0, atol=1e-12):
        raise ValueError("Q must be symmetric")
    if np.linalg.eigvalsh(q)[0] <= 0.0:
        raise ValueError("Q must be positive definite")
    return q


def lyapunov_P(kp: float, kd: float, Q: ArrayLike | None = None) -> FloatArray:
    """Solve Aᵀ P + P A = -Q (eq. 17) for the symmetric P, A from :func:`error_matrix`.

    With P = [[p11, p12], [p12, p22]] the equation is three linear equations:
    -2 kp p12 = -q11;  p11 - kd p12 - kp p22 = -q12;  2 p12 - 2 kd p22 = -q22.

    Args:
        kp, kd: gains > 0.
        Q: symmetric positive definite 2x2 matrix, identity by default.

    Raises:
        ValueError: on non-positive gains or an invalid Q.
    """
    error_matrix(kp, kd)
    q = _check_Q(Q)
    M = np.array([[0.0, -2.0 * kp, 0.0], [1.0, -kd, -kp], [0.0, 2.0, -2.0 * kd]])
    rhs = -np.array([q[0, 0], q[0, 1], q[1, 1]])
    p11, p12, p22 = np.linalg.solve(M, rhs)
    return np.array([[p11, p12], [p12, p22]])


def ultimate_bound(
    kp: float,
    kd: float,
    theta: float,
    delta_eta_max: float,
    Q: ArrayLike | None = None,
) -> BoundResult:
    """Ultimate bound on ‖x‖ for |Δη̂| ≤ ``delta_eta_max`` (eq. 15-24).

    Args:
        kp, kd: gains > 0 of eq. (5).
        theta: the split 0 < θ < 1 of eq. (22).
        delta_eta_max: bound on the fused-command error |Δη̂| (deg/s³), ≥ 0.
        Q: symmetric positive definite weight of eq. (17), identity by default.

    Raises:
        ValueError: on θ outside (0, 1), a negative disturbance bound, bad gains or Q.
    """
    if not 0.0 < theta < 1.0:
        raise ValueError(f"theta must be in (0, 1), got {theta}")
    if not delta_eta_max >= 0.0:
        raise ValueError(f"delta_eta_max must be >= 0, got {delta_eta_max}")
    q = _check_Q(Q)
    P = lyapunov_P(kp, kd, q)
    eig_p = np.linalg.eigvalsh(P)
    lmin_p, lmax_p = float(eig_p[0]), float(eig_p[-1])
    lmin_q = float(np.linalg.eigvalsh(q)[0])
    mu = 2.0 * lmax_p * delta_eta_max / (lmin_q * theta)
    b = math.sqrt(lmax_p / lmin_p) * mu
    b_printed = 2.0 * lmax_p / lmin_q * math.sqrt(lmax_p / lmin_p * delta_eta_max / theta)
    return BoundResult(
        P=P,
        Q=q,
        lambda_min_Q=lmin_q,
        lambda_max_P=lmax_p,
        lambda_min_P=lmin_p,
        mu=mu,
        b=b,
        b_printed=b_printed,
    )


def simulate_error_dynamics(
    kp: float,
    kd: float,
    disturbance: Callable[[float], float],
    x0: ArrayLike,
    t_end: float,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """Integrate eq. (12) ω̃'' + kd ω̃' + kp ω̃ = Δη̂(t) with classical RK4.

    Args:
        kp, kd: gains > 0.
        disturbance: Δη̂(t) (deg/s³) as a function of time (s).
        x0: initial [ω̃, ω̃'] (deg/s, deg/s²).
        t_end: end time (s) > 0.
        dt: step (s) > 0.

    Returns:
        ``(t, x)`` with t of shape (N,) and x of shape (N, 2), t[0] = 0.

    Raises:
        ValueError: on bad gains, x0 shape, t_end or dt.
    """
    A = error_matrix(kp, kd)
    if not (t_end > 0.0 and dt > 0.0):
        raise ValueError(f"t_end and dt must be > 0, got t_end={t_end}, dt={dt}")
    state = np.asarray(x0, dtype=float).reshape(-1)
    if state.shape != (2,):
        raise ValueError(f"x0 must have 2 elements, got {state.shape[0]}")
    n = int(math.ceil(t_end / dt - 1e-9))
    t: FloatArray = np.arange(n + 1, dtype=np.float64) * dt
    x = np.empty((n + 1, 2))
    x[0] = state
    a10, a11 = A[1, 0], A[1, 1]

    def f(tt: float, s0: float, s1: float) -> tuple[float, float]:
        return s1, a10 * s0 + a11 * s1 + disturbance(tt)

    s0, s1 = float(state[0]), float(state[1])
    for i in range(n):
        ti = float(t[i])
        k1 = f(ti, s0, s1)
        k2 = f(ti + dt / 2, s0 + dt / 2 * k1[0], s1 + dt / 2 * k1[1])
        k3 = f(ti + dt / 2, s0 + dt / 2 * k2[0], s1 + dt / 2 * k2[1])
        k4 = f(ti + dt, s0 + dt * k3[0], s1 + dt * k3[1])
        s0 += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        s1 += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        x[i + 1, 0], x[i + 1, 1] = s0, s1
    return t, x


def fused_error_variance(variances: Iterable[float]) -> float:
    """Variance of the inverse-variance (information filter) fusion: 1 / Σ 1/σᵢ².

    ``inf`` entries (eliminated sources) contribute nothing; with no finite source the
    result is ``inf``. The result is never larger than the smallest σᵢ².

    Raises:
        ValueError: on a variance that is not > 0 (or is nan).
    """
    info = 0.0
    for v in variances:
        var = float(v)
        if not var > 0.0:
            raise ValueError(f"variances must be > 0, got {v}")
        info += 1.0 / var
    return 1.0 / info if info > 0.0 else math.inf
