"""The paper's Table 3 performance indexes (safety, average velocity, smoothness, distance, time).

Batch (:func:`compute_metrics`) and incremental (:class:`MetricsAccumulator`) versions give the
same numbers; :func:`ideal_metrics` gives the ideal column. Units: mm, mm/s, deg, m, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "INDEX_KEYS",
    "PAPER_TABLE3",
    "PAPER_IDEAL",
    "MetricsAccumulator",
    "compute_metrics",
    "ideal_metrics",
    "smoothness_of_turn",
    "metrics_from_samples",
]

INDEX_KEYS: tuple[str, ...] = (
    "safety_mm",
    "average_velocity_mm_s",
    "smoothness_deg",
    "smoothness_cycle_deg",
    "travelled_distance_m",
    "elapsed_time_s",
)

# Table 3 of the paper, "Obtained Value" and "Ideal Value" columns (smoothness per cycle is not
# in the paper).
PAPER_TABLE3: dict[str, float] = {
    "safety_mm": 172.0,
    "average_velocity_mm_s": 293.0,
    "smoothness_deg": 0.89,
    "travelled_distance_m": 16.14,
    "elapsed_time_s": 55.10,
}
PAPER_IDEAL: dict[str, float] = {
    "safety_mm": 500.0,
    "average_velocity_mm_s": 300.0,
    "smoothness_deg": 0.32,
    "travelled_distance_m": 17.00,
    "elapsed_time_s": 56.67,
}

_TWO_PI = 2.0 * math.pi
# Tolerance on the resampling grid so that t0 + k*p landing on t_end by rounding is included (s).
_GRID_EPS = 1e-9


def _wrap_pi(a: float) -> float:
    """Wrap an angle difference to [-pi, pi) (rad)."""
    return (a + math.pi) % _TWO_PI - math.pi


def _snapshot(
    safety: float,
    distance_mm: float,
    elapsed_s: float,
    resampled_sum_rad: float,
    resampled_n: int,
    cycle_sum_rad: float,
    cycle_n: int,
) -> dict[str, float]:
    return {
        "safety_mm": safety,
        "average_velocity_mm_s": distance_mm / elapsed_s if elapsed_s > 0.0 else 0.0,
        "smoothness_deg": math.degrees(resampled_sum_rad / resampled_n) if resampled_n else 0.0,
        "smoothness_cycle_deg": math.degrees(cycle_sum_rad / cycle_n) if cycle_n else 0.0,
        "travelled_distance_m": distance_mm / 1000.0,
        "elapsed_time_s": elapsed_s,
    }


class MetricsAccumulator:
    """Table 3 indexes accumulated sample by sample (amortised O(1) per sample).

    Args:
        smoothness_period_s: resampling period of the smoothness index (s), default 0.2 s.

    Headings may be wrapped or continuous: each step is taken as the shortest signed angle,
    so a crossing of ±π never counts as a 360° jump. Sonar ranges that are ``nan`` (no fresh
    reading) or ``inf`` (no echo) do not lower the safety index.
    """

    __slots__ = (
        "_period",
        "_n",
        "_t0",
        "_t",
        "_x",
        "_y",
        "_th_raw",
        "_th_u",
        "_dist",
        "_safety",
        "_cyc_sum",
        "_k",
        "_grid_th",
        "_res_sum",
    )

    def __init__(self, smoothness_period_s: float = 0.2) -> None:
        if not smoothness_period_s > 0.0:
            raise ValueError(f"smoothness_period_s must be > 0, got {smoothness_period_s}")
        self._period = float(smoothness_period_s)
        self._n = 0
        self._t0 = 0.0
        self._t = 0.0
        self._x = 0.0
        self._y = 0.0
        self._th_raw = 0.0
        self._th_u = 0.0
        self._dist = 0.0
        self._safety = math.inf
        self._cyc_sum = 0.0
        self._k = 0  # index of the last resampling grid point consumed
        self._grid_th = 0.0  # unwrapped heading at that grid point (rad)
        self._res_sum = 0.0

    @property
    def count(self) -> int:
        """Number of samples added."""
        return self._n

    def add(self, t: float, x: float, y: float, th: float, d_min_sonar_mm: float) -> None:
        """Add one sample: time (s), position (mm), heading (rad), least sonar range (mm).

        Raises:
            ValueError: if ``t`` goes backwards.
        """
        if not math.isnan(d_min_sonar_mm) and d_min_sonar_mm < self._safety:
            self._safety = float(d_min_sonar_mm)
        if self._n == 0:
            self._n = 1
            self._t0 = self._t = float(t)
            self._x, self._y = float(x), float(y)
            self._th_raw = self._th_u = self._grid_th = float(th)
            return
        if t < self._t:
            raise ValueError(f"time went backwards: {t} < {self._t}")
        step = _wrap_pi(float(th) - self._th_raw)
        th_u = self._th_u + step
        self._dist += math.hypot(x - self._x, y - self._y)
        self._cyc_sum += abs(step)
        # Resampling grid points t0 + k*p falling in (t_prev, t]: interpolate linearly.
        period, t0, t_prev, th_prev = self._period, self._t0, self._t, self._th_u
        span = t - t_prev
        k = self._k + 1
        tk = t0 + k * period
        while tk <= t + _GRID_EPS:
            frac = (tk - t_prev) / span if span > 0.0 else 1.0
            frac = min(max(frac, 0.0), 1.0)
            th_k = th_prev + frac * (th_u - th_prev)
            self._res_sum += abs(th_k - self._grid_th)
            self._grid_th = th_k
            self._k = k
            k += 1
            tk = t0 + k * period
        self._n += 1
        self._t, self._x, self._y = float(t), float(x), float(y)
        self._th_raw, self._th_u = float(th), th_u

    def snapshot(self) -> dict[str, float]:
        """The indexes so far, keys as in :data:`INDEX_KEYS` (safety ``inf`` if no reading)."""
        return _snapshot(
            self._safety,
            self._dist,
            self._t - self._t0,
            self._res_sum,
            self._k,
            self._cyc_sum,
            max(self._n - 1, 0),
        )


def compute_metrics(
    t_s: ArrayLike,
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    th_rad: ArrayLike,
    d_min_sonar_mm: ArrayLike,
    smoothness_period_s: float = 0.2,
) -> dict[str, float]:
    """Table 3 indexes of a whole trajectory (same numbers as :class:`MetricsAccumulator`).

    Args:
        t_s: sample times (s), non-decreasing.
        x_mm, y_mm: positions (mm).
        th_rad: headings (rad), wrapped or continuous.
        d_min_sonar_mm: least sonar range at each sample (mm; ``nan``/``inf`` = no reading).
        smoothness_period_s: resampling period of the smoothness index (s).

    Raises:
        ValueError: on arrays of different lengths, time going backwards, or a bad period.
    """
    if not smoothness_period_s > 0.0:
        raise ValueError(f"smoothness_period_s must be > 0, got {smoothness_period_s}")
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x_mm, dtype=float)
    y = np.asarray(y_mm, dtype=float)
    th = np.asarray(th_rad, dtype=float)
    d = np.asarray(d_min_sonar_mm, dtype=float)
    n = t.shape[0]
    if not (x.shape[0] == y.shape[0] == th.shape[0] == d.shape[0] == n):
        raise ValueError("t_s, x_mm, y_mm, th_rad and d_min_sonar_mm must have the same length")
    valid = d[~np.isnan(d)]
    safety = float(valid.min()) if valid.size else math.inf
    if n == 0:
        return _snapshot(safety, 0.0, 0.0, 0.0, 0, 0.0, 0)
    if np.any(np.diff(t) < 0.0):
        raise ValueError("t_s must be non-decreasing")
    steps = (np.diff(th) + math.pi) % _TWO_PI - math.pi
    th_u = th[0] + np.concatenate(([0.0], np.cumsum(steps)))
    dist = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    elapsed = float(t[-1] - t[0])
    k_max = int(math.floor((elapsed + _GRID_EPS) / smoothness_period_s))
    while k_max > 0 and t[0] + k_max * smoothness_period_s > t[-1] + _GRID_EPS:
        k_max -= 1
    grid = t[0] + np.arange(k_max + 1) * smoothness_period_s
    grid_th = np.interp(np.minimum(grid, t[-1]), t, th_u) if n > 1 else np.full(1, th[0])
    res_sum = float(np.sum(np.abs(np.diff(grid_th))))
    return _snapshot(
        safety, dist, elapsed, res_sum, k_max, float(np.sum(np.abs(steps))), n - 1
    )


def smoothness_of_turn(turn_deg: float, elapsed_s: float, period_s: float = 0.2) -> float:
    """Smoothness index (deg) of a route turning ``turn_deg`` in total over ``elapsed_s``.

    Resampled at ``period_s`` there are ``elapsed_s / period_s`` intervals, e.g. one 90° turn
    over 56.67 s at 0.2 s gives 0.3176°.
    """
    if not (elapsed_s > 0.0 and period_s > 0.0):
        raise ValueError("elapsed_s and period_s must be > 0")
    return abs(turn_deg) * period_s / elapsed_s


def ideal_metrics(
    route_length_mm: float,
    route_smoothness_deg: float,
    route_clearance_mm: float | None = None,
    v_max_mm_s: float = 300.0,
    smoothness_period_s: float = 0.2,
    cycle_period_s: float = 0.1,
) -> dict[str, float]:
    """Ideal column of Table 3 for a route (keys as :data:`INDEX_KEYS`).

    Args:
        route_length_mm: shortest collision-free path length (mm), 17000 for the office route.
        route_smoothness_deg: ideal smoothness index at ``smoothness_period_s`` (deg), e.g.
            ``smoothness_of_turn(90, 56.67)``.
        route_clearance_mm: least distance (mm) from the robot's body to a solid along the
            route, the best safety a run can have; without it the ideal safety is unknown.
        v_max_mm_s: top speed (mm/s); elapsed time = length / v_max.
        smoothness_period_s: period at which ``route_smoothness_deg`` is given (s).
        cycle_period_s: control cycle period (s) for the per-cycle smoothness figure, which
            scales with the period (same total turn spread over more intervals).
    """
    if not (v_max_mm_s > 0.0 and smoothness_period_s > 0.0 and cycle_period_s > 0.0):
        raise ValueError("v_max_mm_s, smoothness_period_s and cycle_period_s must be > 0")
    ideal = {
        "average_velocity_mm_s": float(v_max_mm_s),
        "smoothness_deg": float(route_smoothness_deg),
        "smoothness_cycle_deg": float(route_smoothness_deg) * cycle_period_s / smoothness_period_s,
        "travelled_distance_m": route_length_mm / 1000.0,
        "elapsed_time_s": route_length_mm / v_max_mm_s,
    }
    if route_clearance_mm is not None:
        ideal["safety_mm"] = float(route_clearance_mm)
    return ideal


def metrics_from_samples(
    samples: Sequence[tuple[float, float, float, float, float]],
    smoothness_period_s: float = 0.2,
) -> dict[str, float]:
    """Convenience: :func:`compute_metrics` on ``(t, x, y, th, d_min)`` tuples."""
    if not samples:
        return compute_metrics([], [], [], [], [], smoothness_period_s)
    cols = np.asarray(samples, dtype=float)
    return compute_metrics(
        cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3], cols[:, 4], smoothness_period_s
    )
