"""Where the robot is after a reconnect, from fresh sonar echoes matched to the grid.

A controller that is opened again restarts its odometry at (0, 0, 0), and nothing tells the
host how far the robot drove while the link was down: until the watchdog stops it (2 s by
default) it goes on with the last command. The loop then goes on from the last pose it knew,
which can be 0.2 m and 10° wrong. The grid built before the loss still holds the walls, in
the frame the mission has used all along. Echoes read after the reconnect, placed with the
new odometry and the last known pose, are the same walls seen from a pose that is slightly
off; the correction is the rigid motion that lays them back on the grid.

The match is a correlative scan match (Olson's, in miniature) on a likelihood field. Each
echo's end point on the disc's axis is scored by its distance ``d`` to the nearest occupied
cell: ``log(z_hit · exp(-d² / 2σ²) + z_rand)``, so that a stray echo (a person, a specular
reading, something new) costs a bounded amount. Scoring the point of an arc across the cone
nearest to a wall instead (the nearest surface in the cone answers) was tried and turned
the pose more than the axis point did (docs/mapping.md). A Gaussian prior on the
correction keeps the pose where the odometry put it when the echoes cannot tell (along a
bare corridor). The search covers ``reach_mm`` and ``reach_rad`` each way on a coarse lattice
and then refines round the best point on a fine one. Lengths in mm, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

__all__ = ["Anchor", "match_to_grid"]

FloatArray = NDArray[np.float64]

_Z_HIT, _Z_RAND = 0.9, 0.1
_FAR_MM = 1000.0  # the likelihood field stops here: farther is "no wall near", all alike


@dataclass(frozen=True, slots=True)
class Anchor:
    """The correction found: a rigid motion about the pivot (mm, mm, rad), its score and the
    score of no correction (log likelihood plus log prior, nats), and the echoes used."""

    dx_mm: float
    dy_mm: float
    dth_rad: float
    score: float
    score_unmoved: float
    echoes: int

    @property
    def gain(self) -> float:
        """How much better the correction explains the echoes than none (nats)."""
        return self.score - self.score_unmoved


def match_to_grid(occupied: NDArray[np.bool_], origin_mm: tuple[float, float],
                  resolution_mm: float, points: FloatArray, pivot: tuple[float, float], *,
                  reach_mm: float = 600.0, reach_rad: float = math.radians(25.0),
                  sigma_mm: float = 100.0, prior_mm: float = 400.0,
                  prior_rad: float = math.radians(15.0)) -> Anchor | None:
    """The rigid motion about ``pivot`` (mm) that best lays ``points`` (N, 2: echo end points
    in the world frame as the loop believes it, mm) on the ``occupied`` cells (rows y,
    columns x; cell (0, 0)'s corner at ``origin_mm``, cells of ``resolution_mm``). None with
    fewer than 8 points or no occupied cell."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    if n < 8 or not occupied.any():
        return None
    field = np.minimum(ndimage.distance_transform_edt(~occupied) * resolution_mm, _FAR_MM)
    rel = pts - np.asarray(pivot, dtype=np.float64)

    def score(cand: FloatArray) -> FloatArray:
        c, s = np.cos(cand[:, 2:3]), np.sin(cand[:, 2:3])
        xs = pivot[0] + cand[:, 0:1] + c * rel[:, 0] - s * rel[:, 1]
        ys = pivot[1] + cand[:, 1:2] + s * rel[:, 0] + c * rel[:, 1]
        cols = np.floor((xs - origin_mm[0]) / resolution_mm).astype(np.intp)
        rows = np.floor((ys - origin_mm[1]) / resolution_mm).astype(np.intp)
        inside = (rows >= 0) & (rows < field.shape[0]) & (cols >= 0) & (cols < field.shape[1])
        d = np.where(inside, field[rows.clip(0, field.shape[0] - 1),
                                   cols.clip(0, field.shape[1] - 1)], _FAR_MM)
        ll = np.log(_Z_HIT * np.exp(-0.5 * (d / sigma_mm) ** 2) + _Z_RAND).sum(axis=1)
        prior = -0.5 * ((cand[:, 0] ** 2 + cand[:, 1] ** 2) / prior_mm ** 2
                        + (cand[:, 2] / prior_rad) ** 2)
        return ll + prior  # type: ignore[no-any-return]

    def lattice(centre: FloatArray, half_mm: float, step_mm: float, half_rad: float,
                step_rad: float) -> FloatArray:
        d = np.arange(-half_mm, half_mm + 1e-9, step_mm)
        a = np.arange(-half_rad, half_rad + 1e-12, step_rad)
        gx, gy, ga = np.meshgrid(centre[0] + d, centre[1] + d, centre[2] + a, indexing="ij")
        return np.column_stack((gx.ravel(), gy.ravel(), ga.ravel()))

    best = np.zeros(3)
    for half_mm, step_mm, half_rad, step_rad in (
            (reach_mm, 50.0, reach_rad, math.radians(2.0)),
            (50.0, 10.0, math.radians(2.0), math.radians(0.5))):
        cand = lattice(best, half_mm, step_mm, half_rad, step_rad)
        scores = score(cand)
        best = cand[int(np.argmax(scores))]
    final = float(score(best[None, :])[0])
    unmoved = float(score(np.zeros((1, 3)))[0])
    return Anchor(float(best[0]), float(best[1]), float(best[2]), final, unmoved, n)
