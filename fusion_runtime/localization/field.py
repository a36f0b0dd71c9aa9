"""The map as the localizer sees it: the distance from every cell of a grid to the nearest
line of the map, and the cells a robot can stand in.

The grid covers the map's bounds plus ``max_distance_mm`` on every side; a cell's distance
is that of its centre to the nearest rasterised line, in mm, capped at ``max_distance_mm``.
Beyond the grid the distance is the cap: the outermost ring of cells holds the cap, and a
point outside reads the nearest cell of that ring, so a lookup needs no test of its own.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from p2dx_maps.world import World, segment_samples

__all__ = ["LikelihoodField"]

FloatArray = NDArray[np.float64]


class LikelihoodField:
    """Distances (mm) to the nearest map line on a grid of ``resolution_mm`` cells.

    ``world``: its walls and boxes are the lines (everything solid the sonar can see).
    """

    def __init__(self, world: World, resolution_mm: float = 50.0,
                 max_distance_mm: float = 2000.0) -> None:
        if not resolution_mm > 0.0:
            raise ValueError(f"resolution_mm must be positive, got {resolution_mm}")
        self.world = world
        self.resolution_mm = float(resolution_mm)
        self.max_distance_mm = float(max_distance_mm)
        xmin, ymin, xmax, ymax = world.bounds
        pad = self.max_distance_mm
        self.x0 = xmin - pad
        self.y0 = ymin - pad
        res = self.resolution_mm
        self.ncols = int(math.ceil((xmax - xmin + 2 * pad) / res)) + 1
        self.nrows = int(math.ceil((ymax - ymin + 2 * pad) / res)) + 1
        occupied = self._rasterise(world.segments)
        if occupied.any():
            dist = ndimage.distance_transform_edt(~occupied) * res
        else:
            dist = np.full(occupied.shape, self.max_distance_mm)
        self.occupied = occupied
        # rows are y, columns x; float64 so a lookup needs no conversion
        dist = np.minimum(dist, self.max_distance_mm).astype(np.float64)
        dist[0, :] = dist[-1, :] = dist[:, 0] = dist[:, -1] = self.max_distance_mm
        self.distance_mm: FloatArray = dist
        self._flat = dist.ravel()

    def _rasterise(self, segments: FloatArray) -> NDArray[np.bool_]:
        """The cells each segment passes through (sampled every half cell)."""
        grid = np.zeros((self.nrows, self.ncols), dtype=bool)
        if len(segments) == 0:
            return grid
        xs, ys = segment_samples(segments, 0.5 * self.resolution_mm)
        ix, iy = self.cells(xs, ys)
        grid[iy, ix] = True
        return grid

    def cells(self, xs: FloatArray, ys: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The (column, row) of each point (mm), clipped to the grid."""
        res = self.resolution_mm
        ix = np.clip(((xs - self.x0) / res).astype(np.intp), 0, self.ncols - 1)
        iy = np.clip(((ys - self.y0) / res).astype(np.intp), 0, self.nrows - 1)
        return ix, iy

    def index(self, xs: FloatArray, ys: FloatArray) -> NDArray[np.intp]:
        """The flat (row-major) index of each point's cell (mm, any shape), clipped to the
        grid: a point outside, or nan, reads a cell of the border ring."""
        inv = 1.0 / self.resolution_mm
        return self.index_cells((xs - self.x0) * inv, (ys - self.y0) * inv)

    def index_cells(self, gx: FloatArray, gy: FloatArray) -> NDArray[np.intp]:
        """:meth:`index` of points given in cells from the grid's corner (column, row as
        floats, any shape); ``gx`` and ``gy`` are clipped in place."""
        # fmax and fmin, unlike clip, turn nan into the bound
        np.fmin(np.fmax(gx, 0.0, out=gx), self.ncols - 1.0, out=gx)
        np.fmin(np.fmax(gy, 0.0, out=gy), self.nrows - 1.0, out=gy)
        flat = gy.astype(np.intp)
        flat *= self.ncols
        flat += gx.astype(np.intp)
        return flat

    def distance(self, xs: FloatArray, ys: FloatArray) -> FloatArray:
        """Distance (mm) from each point (mm, any shape) to the nearest line, at most
        ``max_distance_mm``; the cap outside the grid and for nan points."""
        return self._flat[self.index(xs, ys)]  # type: ignore[no-any-return]

    def free_cells(self, clearance_mm: float,
                   seed_mm: tuple[float, float] | None = None) -> FloatArray:
        """Centres (K, 2) mm of the cells at least ``clearance_mm`` from every line; with
        ``seed_mm`` only those connected to it (the building's inside, not the space around
        it). Empty when the seed itself is not free."""
        free = self.distance_mm >= clearance_mm
        if seed_mm is not None:
            labels, _ = ndimage.label(free)
            ix, iy = self.cells(np.array([seed_mm[0]]), np.array([seed_mm[1]]))
            label = int(labels[int(iy[0]), int(ix[0])])
            if label == 0:
                return np.zeros((0, 2))
            free = labels == label
        iy, ix = np.nonzero(free)
        res = self.resolution_mm
        return np.column_stack((self.x0 + (ix + 0.5) * res, self.y0 + (iy + 0.5) * res))
