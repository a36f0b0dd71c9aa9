"""A map's solid line segments as an occupancy grid, for nav_msgs/OccupancyGrid.

The p2dx_maps World is vector data (walls and obstacles as segments, mm). ROS displays and
planners want a raster: cells of ``resolution_mm`` in rows from the grid's origin (its
lower-left corner), row-major with x fastest, 100 = occupied, 0 = free. Every cell a segment
passes through is occupied; the rest of the bounding box (plus a margin) is free: the map
says nothing is there. A very large map is coarsened (the resolution doubled) until the grid
has at most ``max_cells`` cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from p2dx_maps.world import World

__all__ = ["Grid", "rasterize", "OCCUPIED", "FREE"]

OCCUPIED = 100
FREE = 0


@dataclass(frozen=True)
class Grid:
    """An occupancy grid: ``cells[row, col]`` (int8), row 0 at ``origin_mm``'s y; each cell
    ``resolution_mm`` square; ``origin_mm`` the lower-left corner of cell (0, 0) in the map
    frame (mm)."""

    cells: npt.NDArray[np.int8]
    resolution_mm: float
    origin_mm: tuple[float, float]

    @property
    def width(self) -> int:
        """Columns (cells along x)."""
        return int(self.cells.shape[1])

    @property
    def height(self) -> int:
        """Rows (cells along y)."""
        return int(self.cells.shape[0])


def rasterize(world: World, resolution_mm: float = 50.0, margin_mm: float = 500.0,
              max_cells: int = 16_000_000) -> Grid:
    """The world's segments (walls then obstacles) on a grid of ``resolution_mm`` cells, the
    world's bounds (its segments and start) grown by ``margin_mm`` on every side."""
    if not resolution_mm > 0.0:
        raise ValueError(f"resolution must be positive, got {resolution_mm}")
    segs = np.asarray(world.segments, dtype=float).reshape(-1, 4)
    bx0, by0, bx1, by1 = world.bounds
    xmin, ymin = bx0 - margin_mm, by0 - margin_mm
    xmax, ymax = bx1 + margin_mm, by1 + margin_mm
    res = float(resolution_mm)
    while True:
        width = max(1, math.ceil((xmax - xmin) / res))
        height = max(1, math.ceil((ymax - ymin) / res))
        if width * height <= max_cells:
            break
        res *= 2.0
    cells = np.full((height, width), FREE, dtype=np.int8)
    if len(segs):
        # sample every segment at most half a cell apart, ends included
        lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
        counts = np.maximum(2, np.ceil(lengths / (0.5 * res)).astype(np.int64) + 1)
        idx = np.repeat(np.arange(len(segs)), counts)
        starts = np.cumsum(counts) - counts
        frac = (np.arange(int(counts.sum())) - np.repeat(starts, counts)) / np.repeat(
            counts - 1, counts)
        s = segs[idx]
        xs = s[:, 0] + frac * (s[:, 2] - s[:, 0])
        ys = s[:, 1] + frac * (s[:, 3] - s[:, 1])
        cols = np.clip(((xs - xmin) / res).astype(np.int64), 0, width - 1)
        rows = np.clip(((ys - ymin) / res).astype(np.int64), 0, height - 1)
        cells[rows, cols] = OCCUPIED
    return Grid(cells, res, (xmin, ymin))
