"""Sonar sensor models: how likely a set of sonar readings is from each particle's pose.

A :class:`SonarScan` holds readings taken over the last moments, each brought into the robot
frame of now: where its disc was (mm), which way it looked (rad) and what it read (mm; inf =
no echo). Both models return one log likelihood per particle.

- :class:`LikelihoodFieldModel` (Probabilistic Robotics 6.4, amcl's default): the distance
  from each echo to the nearest map line, scored by a Gaussian mixed with a uniform chance
  of a random reading. Readings of no echo say nothing and are left out.
- :class:`BeamModel` (Probabilistic Robotics 6.3): each reading against the range the map
  gives along the disc's axis from the particle, as a mixture of a hit, an early echo, no
  echo and a random reading. Sonar needs the no-echo part: a wall met at a glancing angle
  sends the ping away and the disc hears nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fusion_runtime.localization.field import LikelihoodField
from p2dx_maps.world import World

__all__ = ["SonarScan", "SensorModel", "LikelihoodFieldModel", "BeamModel"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SonarScan:
    """Readings in the robot frame of now: disc positions ``x_mm``, ``y_mm``, axis headings
    ``th_rad`` and ranges ``range_mm`` (inf = no echo), all of shape (B,)."""

    x_mm: FloatArray
    y_mm: FloatArray
    th_rad: FloatArray
    range_mm: FloatArray

    def __len__(self) -> int:
        return len(self.range_mm)

    @property
    def echoes(self) -> int:
        """How many readings heard an echo."""
        return int(np.isfinite(self.range_mm).sum())


class SensorModel(Protocol):
    """A model of the sonar: the log likelihood of ``scan`` from each of ``poses`` (N, 3)."""

    def log_likelihood(self, poses: FloatArray, scan: SonarScan) -> FloatArray: ...


class LikelihoodFieldModel:
    """Echo endpoints against the distance to the nearest line (``field``).

    p(reading) = z_hit exp(-d^2 / 2 sigma^2) + z_rand, d the distance (mm) from the echo to
    the nearest line; the log likelihood of a pose is the sum over echoes. log p is
    tabulated once per cell of the field, so an update only looks it up.
    """

    def __init__(self, field: LikelihoodField, sigma_hit_mm: float, z_hit: float,
                 z_rand: float) -> None:
        self.field = field
        self.sigma_hit_mm = sigma_hit_mm
        self.z_hit = z_hit
        self.z_rand = max(z_rand, 1e-9)
        self._log_p = self.log_p(field.distance_mm).ravel()  # flat, as field.index counts

    def log_p(self, d_mm: FloatArray) -> FloatArray:
        """log p(reading) of echoes ``d_mm`` from the nearest line."""
        return np.log(self.z_hit * np.exp(-0.5 * (d_mm / self.sigma_hit_mm) ** 2)  # type: ignore[no-any-return]
                      + self.z_rand)

    def log_likelihood(self, poses: FloatArray, scan: SonarScan) -> FloatArray:
        keep = np.isfinite(scan.range_mm)
        if not keep.any():
            return np.zeros(len(poses))
        r = scan.range_mm[keep]
        th = scan.th_rad[keep]
        ex = scan.x_mm[keep] + r * np.cos(th)  # echoes in the robot frame (mm)
        ey = scan.y_mm[keep] + r * np.sin(th)
        # the echoes in the map for every pose, in cells of the field (few, in-place numpy
        # calls: the update runs between two cycles)
        field = self.field
        inv = 1.0 / field.resolution_mm
        ex *= inv
        ey *= inv
        c = np.cos(poses[:, 2])[:, None]
        s = np.sin(poses[:, 2])[:, None]
        gx = c * ex
        gx -= s * ey
        gx += ((poses[:, 0] - field.x0) * inv)[:, None]
        gy = s * ex
        gy += c * ey
        gy += ((poses[:, 1] - field.y0) * inv)[:, None]
        return self._log_p[field.index_cells(gx, gy)].sum(axis=1)  # type: ignore[no-any-return]


class BeamModel:
    """Each reading against the map's range along the disc's axis (the world's ray caster:
    in C when built, else its Python walk, one ray at a time).

    The mixture of Probabilistic Robotics: z_hit N(r; r*, sigma) + z_short lambda e^(-lambda r)
    (r < r*) + z_max [no echo] + z_rand / max_range, r* the expected range (mm).
    """

    def __init__(self, world: World, max_range_mm: float, min_range_mm: float,
                 sigma_hit_mm: float, z_hit: float, z_short: float, z_max: float,
                 z_rand: float, lambda_short_per_mm: float) -> None:
        self.world = world
        self.max_range_mm = max_range_mm
        self.min_range_mm = min_range_mm
        self.sigma_hit_mm = sigma_hit_mm
        self.z_hit, self.z_short, self.z_max, self.z_rand = z_hit, z_short, z_max, z_rand
        self.lambda_short = lambda_short_per_mm

    def expected(self, poses: FloatArray, scan: SonarScan) -> FloatArray:
        """The map's range (mm; max_range_mm for no echo) of every reading from every pose,
        shape (N, B)."""
        mounts = list(zip(scan.x_mm.tolist(), scan.y_mm.tolist(), scan.th_rad.tolist(),
                          strict=True))
        discs = list(range(len(mounts)))
        out = np.empty((len(poses), len(mounts)))
        caster = self.world.sonar_caster()
        for k, (x, y, th) in enumerate(poses.tolist()):
            if caster is not None:
                out[k] = caster(x, y, th, mounts, discs, self.max_range_mm, self.min_range_mm)
            else:
                out[k] = self._cast(x, y, th, mounts)
        return out

    def _cast(self, x: float, y: float, th: float,
              mounts: list[tuple[float, float, float]]) -> list[float]:
        c, s = math.cos(th), math.sin(th)
        ranges = []
        for mx, my, mth in mounts:
            ox, oy = x + c * mx - s * my, y + s * mx + c * my
            d, _ = self.world.cast_ray(ox, oy, math.cos(th + mth), math.sin(th + mth),
                                       self.max_range_mm)
            ranges.append(min(max(d, self.min_range_mm), self.max_range_mm))
        return ranges

    def log_likelihood(self, poses: FloatArray, scan: SonarScan) -> FloatArray:
        if len(scan) == 0:
            return np.zeros(len(poses))
        expect = self.expected(poses, scan)
        r = np.where(np.isfinite(scan.range_mm), scan.range_mm, self.max_range_mm)[None, :]
        sigma = self.sigma_hit_mm
        hit = np.exp(-0.5 * ((r - expect) / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
        short = np.where(r < expect, self.lambda_short * np.exp(-self.lambda_short * r), 0.0)
        none = (r >= self.max_range_mm).astype(np.float64)
        p = (self.z_hit * hit + self.z_short * short + self.z_max * none
             + self.z_rand / self.max_range_mm)
        return np.log(p).sum(axis=1)  # type: ignore[no-any-return]
