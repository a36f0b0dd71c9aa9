"""An occupancy grid built from the sonar ring while the robot drives.

Each cell holds the log odds that it is occupied: 0 is unknown, positive occupied, negative
free. A sonar reading is a cone, not a ray: the disc hears the nearest surface anywhere in
its beam. The inverse sensor model of *Probabilistic Robotics* (ch. 9) reads it so:
- the cells inside the cone nearer than the echo by more than the arc's thickness are
  evidence of free space;
- the cells on the arc at the echo's range are evidence of an obstacle;
- the cells beyond the echo, and all cells outside the cone, learn nothing.

A reading without an echo says little: a smooth wall at a glancing angle sends the sound
away, so the grid frees nothing for it unless ``no_echo_free_mm`` is set. Log odds are
clamped to ``[-clamp, +clamp]`` so that a moved box can be unlearnt. With a map the grid
starts from it: the cells of its lines, points and boxes start at the clamp, as occupied as
any evidence can make a cell.

Lengths in mm, angles in rad, the map frame (x, y) throughout. numpy only.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from p2dx_maps.world import World, segment_samples

__all__ = ["SonarGrid"]

FloatArray = NDArray[np.float64]


class SonarGrid:
    """Log-odds occupancy on square cells of ``resolution_mm`` covering ``bounds_mm``
    (xmin, ymin, xmax, ymax).

    A reading updates the cells within ``cone_deg`` (the beam's full width) of its axis and
    within ``max_range_mm`` of its disc: ``l_occ`` to the arc of ``arc_mm`` thickness at the
    echo, ``-l_free`` to the cells nearer than that. Raises ValueError for an empty extent or
    sizes that are not positive.
    """

    def __init__(self, bounds_mm: tuple[float, float, float, float], resolution_mm: float = 100.0,
                 *, cone_deg: float = 15.0, max_range_mm: float = 3000.0, arc_mm: float = 100.0,
                 l_occ: float = 0.9, l_free: float = 0.4, clamp: float = 4.0,
                 no_echo_free_mm: float = 0.0) -> None:
        xmin, ymin, xmax, ymax = bounds_mm
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"the grid's bounds {bounds_mm} enclose no area")
        for name, value in (("resolution_mm", resolution_mm), ("cone_deg", cone_deg),
                            ("max_range_mm", max_range_mm), ("arc_mm", arc_mm),
                            ("l_occ", l_occ), ("l_free", l_free), ("clamp", clamp)):
            if not value > 0.0:
                raise ValueError(f"{name} must be positive, got {value}")
        if no_echo_free_mm < 0.0:
            raise ValueError(f"no_echo_free_mm must be >= 0, got {no_echo_free_mm}")
        self.resolution_mm = float(resolution_mm)
        self.x0, self.y0 = float(xmin), float(ymin)
        self.ncols = int(math.ceil((xmax - xmin) / resolution_mm))
        self.nrows = int(math.ceil((ymax - ymin) / resolution_mm))
        self.half_cone = math.radians(cone_deg) / 2.0
        self.tan_half_cone = math.tan(self.half_cone)
        self.max_range_mm = float(max_range_mm)
        self.arc_mm = float(arc_mm)
        self.l_occ, self.l_free, self.clamp = float(l_occ), float(l_free), float(clamp)
        self.no_echo_free_mm = float(no_echo_free_mm)
        self.log_odds: FloatArray = np.zeros((self.nrows, self.ncols))  # rows y, columns x
        self.readings = 0  # readings integrated

    @classmethod
    def for_world(cls, world: World, margin_mm: float = 1000.0, **kwargs: float) -> SonarGrid:
        """A grid over ``world``'s bounds plus ``margin_mm``, starting from its solids: every
        cell a line, point or box passes through starts at the clamp (occupied)."""
        xmin, ymin, xmax, ymax = world.bounds
        grid = cls((xmin - margin_mm, ymin - margin_mm, xmax + margin_mm, ymax + margin_mm),
                   **kwargs)
        segments = world.segments  # walls, points and boxes
        if len(segments):
            rows, cols = grid.segment_cells(np.asarray(segments, dtype=np.float64))
            grid.log_odds[rows, cols] = grid.clamp
        return grid

    def segment_cells(self, seg: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The cells (rows, columns) the segments (N, 4) mm pass through, sampled every
        half cell, those inside the grid."""
        xs, ys = segment_samples(seg, 0.5 * self.resolution_mm)
        cols = np.floor((xs - self.x0) / self.resolution_mm).astype(np.intp)
        rows = np.floor((ys - self.y0) / self.resolution_mm).astype(np.intp)
        inside = (cols >= 0) & (cols < self.ncols) & (rows >= 0) & (rows < self.nrows)
        return rows[inside], cols[inside]

    def cell_of(self, x_mm: float, y_mm: float) -> tuple[int, int] | None:
        """The (row, column) of the cell holding (x, y) mm, or None outside the grid."""
        c = math.floor((x_mm - self.x0) / self.resolution_mm)
        r = math.floor((y_mm - self.y0) / self.resolution_mm)
        if 0 <= r < self.nrows and 0 <= c < self.ncols:
            return r, c
        return None

    def integrate(self, x_mm: float, y_mm: float, axis_rad: float, range_mm: float,
                  mark: bool = True) -> None:
        """One reading: a disc at (x, y) mm in the map frame, its axis at ``axis_rad``, and
        the range it heard (mm; inf or nan for no echo). ``mark`` False: the cells short of
        the echo are freed, the arc is left as it was (an echo something else explains)."""
        echo = math.isfinite(range_mm)
        if echo:
            # the arc: centres within half its thickness of the echo's range; free: centres
            # a whole thickness nearer, so that the cell holding the surface is never freed
            reach = min(range_mm + self.arc_mm / 2.0, self.max_range_mm)
            free_to = range_mm - self.arc_mm
        else:
            reach = free_to = min(self.no_echo_free_mm, self.max_range_mm)
        self.readings += 1
        if reach <= 0.0:
            return
        res = self.resolution_mm
        # the cells the cone may touch: the bounding box of the disc, its edges' and its
        # axis's ends at full reach, a cell wider each way (for the widening near the disc and
        # an arc bulging past its ends), clipped to the grid
        xs, ys = [x_mm], [y_mm]
        wide = min(self.half_cone + math.atan2(0.5 * res, res), 0.5 * math.pi)
        for a in (axis_rad - wide, axis_rad, axis_rad + wide):
            xs.append(x_mm + reach * math.cos(a))
            ys.append(y_mm + reach * math.sin(a))
        c0 = max(0, math.floor((min(xs) - res - self.x0) / res))
        c1 = min(self.ncols, math.floor((max(xs) + res - self.x0) / res) + 1)
        r0 = max(0, math.floor((min(ys) - res - self.y0) / res))
        r1 = min(self.nrows, math.floor((max(ys) + res - self.y0) / res) + 1)
        if c0 >= c1 or r0 >= r1:
            return
        cx = (self.x0 + (np.arange(c0, c1) + 0.5) * res - x_mm)[None, :]
        cy = (self.y0 + (np.arange(r0, r1) + 0.5) * res - y_mm)[:, None]
        ca, sa = math.cos(axis_rad), math.sin(axis_rad)
        along = cx * ca + cy * sa  # the cell centre's distance along the axis, and across it
        across = np.abs(cy * ca - cx * sa)
        # a cell counts when the cone passes through it, not only its centre: within the
        # cone's half-width at that distance plus half a cell of the axis, ahead of the disc
        in_cone = (along > 0.0) & (across <= along * self.tan_half_cone + 0.5 * res)
        dist2 = cx * cx + cy * cy
        window = self.log_odds[r0:r1, c0:c1]
        near = in_cone & (dist2 <= reach * reach)
        if free_to > 0.0:
            window[near & (dist2 < free_to * free_to)] -= self.l_free
        if mark and echo and range_mm <= self.max_range_mm:
            arc_from = max(range_mm - self.arc_mm / 2.0, 0.0)
            window[near & (dist2 >= arc_from * arc_from)] += self.l_occ
        np.clip(window, -self.clamp, self.clamp, out=window)

    def seen(self) -> tuple[slice, slice] | None:
        """The rows and columns of the smallest box that holds every cell with evidence (log
        odds not 0, the map's cells included), or None while no cell has any."""
        has = self.log_odds != 0.0
        rows = np.flatnonzero(has.any(axis=1))
        if not len(rows):
            return None
        cols = np.flatnonzero(has.any(axis=0))
        return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)

    def occupancy(self, window: tuple[slice, slice] | None = None) -> NDArray[np.int8]:
        """The probability that each cell (of ``window``, rows and columns; all by default) is
        occupied, in percent rounded (0–100), and -1 where nothing is known (log odds 0): the
        values of nav_msgs/OccupancyGrid, rows y and columns x as ``log_odds``."""
        lo = self.log_odds if window is None else self.log_odds[window]
        percent = np.rint(100.0 / (1.0 + np.exp(-lo))).astype(np.int8)
        percent[lo == 0.0] = -1
        return percent

    def occupied(self, threshold: float = 0.0) -> NDArray[np.bool_]:
        """The cells whose log odds exceed ``threshold`` (0: more likely occupied than not)."""
        return self.log_odds > threshold  # type: ignore[no-any-return]
