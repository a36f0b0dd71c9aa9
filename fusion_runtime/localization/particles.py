"""The particle set of Monte Carlo localization: poses and weights in numpy, low-variance
resampling, the KLD bound on how many particles the spread needs, and the estimate with its
covariance.

Poses are rows (x mm, y mm, heading rad) in the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion_runtime.localization.motion import wrap

__all__ = ["Estimate", "ParticleSet", "kld_size", "low_variance_indices", "gaussian_poses",
           "uniform_poses"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Estimate:
    """The weighted mean pose (mm, mm, rad) and its 3 x 3 covariance (mm^2, mm rad, rad^2),
    in the order x, y, heading."""

    x_mm: float
    y_mm: float
    th_rad: float
    cov: tuple[tuple[float, ...], ...]

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x_mm, self.y_mm, self.th_rad

    @property
    def std_xy_mm(self) -> float:
        """The root of the larger positional variance (mm)."""
        c = self.cov
        tr = c[0][0] + c[1][1]
        det = c[0][0] * c[1][1] - c[0][1] ** 2
        return math.sqrt(max(0.5 * tr + math.sqrt(max(0.25 * tr * tr - det, 0.0)), 0.0))

    @property
    def std_th_rad(self) -> float:
        return math.sqrt(max(self.cov[2][2], 0.0))


def kld_size(bins: int, err: float, z: float, low: int, high: int) -> int:
    """Fox's KLD bound: particles enough that the KL distance between the sample and the true
    posterior stays under ``err`` with probability given by the normal quantile ``z``, for a
    posterior occupying ``bins`` histogram bins; within ``low``..``high``."""
    if bins <= 1:
        return low
    k = bins - 1
    a = 2.0 / (9.0 * k)
    n = k / (2.0 * err) * (1.0 - a + math.sqrt(a) * z) ** 3
    return int(min(max(math.ceil(n), low), high))


def low_variance_indices(weights: FloatArray, n: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """``n`` indices drawn in proportion to ``weights`` (summing to 1) by one random offset
    and a comb of n equal steps (Probabilistic Robotics, table 4.4)."""
    comb = (rng.random() + np.arange(n)) / n
    cum = np.cumsum(weights)
    cum[-1] = 1.0  # the sum's rounding must not leave the last tooth without a particle
    return np.searchsorted(cum, comb, side="left").astype(np.intp)


def gaussian_poses(mean: tuple[float, float, float], std_xy_mm: float, std_th_rad: float,
                   n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` poses around ``mean`` (mm, mm, rad), normal in x, y and heading."""
    out = np.empty((n, 3))
    out[:, 0] = mean[0] + rng.normal(0.0, 1.0, n) * std_xy_mm
    out[:, 1] = mean[1] + rng.normal(0.0, 1.0, n) * std_xy_mm
    out[:, 2] = wrap(mean[2] + rng.normal(0.0, 1.0, n) * std_th_rad)
    return out


def uniform_poses(cells: FloatArray, cell_mm: float, n: int,
                  rng: np.random.Generator) -> FloatArray:
    """``n`` poses uniform over the square cells centred at ``cells`` (K, 2) mm, of side
    ``cell_mm``, with any heading."""
    pick = rng.integers(0, len(cells), n)
    out = np.empty((n, 3))
    out[:, 0:2] = cells[pick] + (rng.random((n, 2)) - 0.5) * cell_mm
    out[:, 2] = rng.uniform(-math.pi, math.pi, n)
    return out


class ParticleSet:
    """Poses (N, 3) and normalised weights (N,)."""

    def __init__(self, poses: FloatArray) -> None:
        if len(poses) == 0:
            raise ValueError("a particle set needs at least one particle")
        self.poses = np.ascontiguousarray(poses, dtype=np.float64)
        self.weights = np.full(len(poses), 1.0 / len(poses))

    def __len__(self) -> int:
        return len(self.poses)

    def weigh(self, log_likelihood: FloatArray) -> None:
        """Multiply the weights by exp(``log_likelihood``) and normalise (in logs: a scan of
        many readings underflows as a plain product)."""
        logw = np.log(np.maximum(self.weights, 1e-300)) + log_likelihood
        logw -= logw.max()
        w = np.exp(logw)
        self.weights = w / w.sum()

    def tempered(self, log_likelihood: FloatArray, beta_max: float, min_ess: float) -> float:
        """Weigh by exp(beta log_likelihood) with the largest beta <= ``beta_max`` that leaves
        an effective size of at least ``min_ess`` particles (likelihood tempering: a sharp
        scan over a wide spread would otherwise leave one particle, maybe the wrong one);
        returns the beta used."""
        logw0 = np.log(np.maximum(self.weights, 1e-300))

        def ess(beta: float) -> tuple[float, FloatArray]:
            lw = logw0 + beta * log_likelihood
            w = np.exp(lw - lw.max())
            w /= w.sum()
            return float(1.0 / np.square(w).sum()), w

        size, w = ess(beta_max)
        beta = beta_max
        if size < min_ess:
            lo, hi = 0.0, beta_max
            best = self.weights
            for _ in range(12):  # bisection: beta to within beta_max / 4096
                mid = 0.5 * (lo + hi)
                size, w = ess(mid)
                if size >= min_ess:
                    lo, best = mid, w
                else:
                    hi = mid
            beta, w = lo, best
        self.weights = w
        return beta

    @property
    def effective_size(self) -> float:
        """1 / sum(w^2): how many particles carry the weight."""
        return float(1.0 / np.square(self.weights).sum())

    def bins(self, bin_mm: float, bin_rad: float) -> int:
        """How many (x, y, heading) histogram bins hold a particle."""
        p = self.poses
        # one integer per bin: x and y bins offset to be positive, 2^21 of each and of heading
        bx = np.floor(p[:, 0] / bin_mm).astype(np.int64) + (1 << 20)
        by = np.floor(p[:, 1] / bin_mm).astype(np.int64) + (1 << 20)
        bth = np.floor((p[:, 2] + math.pi) / bin_rad).astype(np.int64)
        return len(np.unique((bx << 42) | (by << 21) | bth))

    def resample(self, n: int, rng: np.random.Generator) -> None:
        """``n`` particles drawn by weight, with equal weights after."""
        idx = low_variance_indices(self.weights, n, rng)
        self.poses = self.poses[idx]
        self.weights = np.full(n, 1.0 / n)

    def replace(self, k: int, poses: FloatArray) -> None:
        """The first ``k`` particles (after a resampling, in no order) become ``poses``."""
        self.poses[:k] = poses[:k]

    def estimate(self) -> Estimate:
        """The weighted mean (the heading as the mean direction) and covariance."""
        w = self.weights
        p = self.poses
        mx = float(w @ p[:, 0])
        my = float(w @ p[:, 1])
        mth = math.atan2(float(w @ np.sin(p[:, 2])), float(w @ np.cos(p[:, 2])))
        d = np.column_stack((p[:, 0] - mx, p[:, 1] - my, wrap(p[:, 2] - mth)))
        cov = (d * w[:, None]).T @ d
        rows = cov.tolist()
        return Estimate(mx, my, mth, (tuple(rows[0]), tuple(rows[1]), tuple(rows[2])))
