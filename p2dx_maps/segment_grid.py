"""A uniform grid of segment buckets: the spatial index behind :class:`p2dx_maps.world.World`'s
queries on large maps (an ARIA map's DATA points become thousands of small boxes).

Every segment is registered in each cell its thickened trace crosses (the segment grown by
``MARGIN_MM`` on every side), so a point of a segment, or a point within ``MARGIN_MM`` of one,
always lies in a cell that lists the segment: a query that looks at every cell a region touches
sees every segment that meets the region. Lengths in mm.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

__all__ = ["SegmentGrid", "MARGIN_MM", "grid_cell_mm"]

MARGIN_MM = 1.0
"""How far (mm) around each segment its cells reach: far above rounding errors of the queries."""

IntArray = NDArray[np.intp]


def grid_cell_mm(segments: NDArray[np.float64]) -> float:
    """Cell side (mm) for a set of segments: about two mean spacings of the segments over
    their bounding box, kept within 100..1000 mm."""
    if len(segments) == 0:
        return 1000.0
    w = float(np.ptp(segments[:, [0, 2]])) + 1.0
    h = float(np.ptp(segments[:, [1, 3]])) + 1.0
    return min(1000.0, max(100.0, 2.0 * math.sqrt(w * h / len(segments))))


class SegmentGrid:
    """Segments (N, 4) [x1, y1, x2, y2] mm bucketed in square cells of ``cell_mm``.

    Cells are numbered row * ncols + col; the buckets are one sorted index array (``order``)
    sliced by ``starts`` (a cell's segments are order[starts[k]:starts[k + 1]], ascending).
    """

    def __init__(self, segments: NDArray[np.float64], cell_mm: float | None = None) -> None:
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        self.cell_mm = float(cell_mm) if cell_mm is not None else grid_cell_mm(seg)
        cs = self.cell_mm
        if len(seg):
            xmin, xmax = float(seg[:, [0, 2]].min()), float(seg[:, [0, 2]].max())
            ymin, ymax = float(seg[:, [1, 3]].min()), float(seg[:, [1, 3]].max())
        else:
            xmin = xmax = ymin = ymax = 0.0
        self.x0 = xmin - cs
        self.y0 = ymin - cs
        self.ncols = int(math.floor((xmax - self.x0) / cs)) + 2
        self.nrows = int(math.floor((ymax - self.y0) / cs)) + 2
        self.x1 = self.x0 + self.ncols * cs
        self.y1 = self.y0 + self.nrows * cs
        keys, ids = self._register(seg)
        by = np.lexsort((ids, keys))
        self.order: IntArray = ids[by].astype(np.intp)
        self.starts: IntArray = np.searchsorted(keys[by], np.arange(self.ncols * self.nrows + 1))

    def _register(self, seg: NDArray[np.float64]) -> tuple[IntArray, IntArray]:
        """(cell key, segment index) of every cell each thickened segment crosses."""
        cs, m = self.cell_mm, MARGIN_MM
        if len(seg) == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        x1, y1, x2, y2 = seg.T
        sx0, sx1 = np.minimum(x1, x2), np.maximum(x1, x2)
        c0 = self._col(sx0 - m)
        c1 = self._col(sx1 + m)
        ncol = c1 - c0 + 1
        sid = np.repeat(np.arange(len(seg)), ncol)
        col = c0[sid] + (np.arange(sid.size) - np.repeat(np.cumsum(ncol) - ncol, ncol))
        # the part of the segment inside the column strip (grown by the margin)
        lo = np.maximum(self.x0 + col * cs - m, sx0[sid])
        hi = np.minimum(self.x0 + (col + 1) * cs + m, sx1[sid])
        ex = (x2 - x1)[sid]
        one_col = (ncol[sid] == 1) | (np.abs(ex) < 1e-9)
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(one_col, 0.0, (y2 - y1)[sid] / np.where(one_col, 1.0, ex))
        ya = y1[sid] + (lo - x1[sid]) * slope
        yb = y1[sid] + (hi - x1[sid]) * slope
        ylo = np.where(one_col, np.minimum(y1, y2)[sid], np.minimum(ya, yb)) - m
        yhi = np.where(one_col, np.maximum(y1, y2)[sid], np.maximum(ya, yb)) + m
        r0, r1 = self._row(ylo), self._row(yhi)
        nrow = r1 - r0 + 1
        pid = np.repeat(np.arange(sid.size), nrow)
        row = r0[pid] + (np.arange(pid.size) - np.repeat(np.cumsum(nrow) - nrow, nrow))
        return row * self.ncols + col[pid], sid[pid]

    def _col(self, x: NDArray[np.float64]) -> IntArray:
        c = np.floor((x - self.x0) / self.cell_mm).astype(np.intp)
        return np.clip(c, 0, self.ncols - 1)

    def _row(self, y: NDArray[np.float64]) -> IntArray:
        r = np.floor((y - self.y0) / self.cell_mm).astype(np.intp)
        return np.clip(r, 0, self.nrows - 1)

    def _span(self, lo: float, hi: float, origin: float, n: int) -> tuple[int, int]:
        a = int(math.floor((lo - origin) / self.cell_mm))
        b = int(math.floor((hi - origin) / self.cell_mm))
        return max(a, 0), min(b, n - 1)

    def in_box(self, xmin: float, ymin: float, xmax: float, ymax: float,
               unique: bool = True) -> IntArray:
        """Ascending indices of the segments listed by any cell the box (mm) touches; with
        ``unique`` False, in cell order and with repeats (a segment once per cell)."""
        c0, c1 = self._span(xmin, xmax, self.x0, self.ncols)
        r0, r1 = self._span(ymin, ymax, self.y0, self.nrows)
        if c0 > c1 or r0 > r1:
            return np.zeros(0, dtype=np.intp)
        st = self.starts
        parts = [self.order[st[r * self.ncols + c0]:st[r * self.ncols + c1 + 1]]
                 for r in range(r0, r1 + 1)]
        every = np.concatenate(parts)
        return np.unique(every) if unique else every

    def cell(self, key: int) -> IntArray:
        """Ascending segment indices of cell ``key`` (row * ncols + col)."""
        return self.order[self.starts[key]:self.starts[key + 1]]

    def covers_all(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        """True when the box (mm) contains the whole grid (a query would list everything)."""
        return xmin <= self.x0 and ymin <= self.y0 and xmax >= self.x1 and ymax >= self.y1

    def ray_walk(self, ox: float, oy: float, dx: float, dy: float, t_max: float
                 ) -> tuple[int, int, float, float, float, float, float] | None:
        """Start of the grid walk (Amanatides and Woo) of the ray from (ox, oy) mm along the
        unit vector (dx, dy) up to t_max mm: (col, row of the first cell, ray distance to the
        next column and row border, distance between column and between row borders, where
        the ray leaves the grid or reaches t_max); None when it misses the grid.
        Step to the next column while its border is nearer than the next row's, else to the
        next row; each cell is left at the nearer of the two borders."""
        cs = self.cell_mm
        t0, t1 = 0.0, t_max
        for o, d, lo, hi in ((ox, dx, self.x0, self.x1), (oy, dy, self.y0, self.y1)):
            if d == 0.0:
                if not lo <= o <= hi:
                    return None
                continue
            ta, tb = (lo - o) / d, (hi - o) / d
            if ta > tb:
                ta, tb = tb, ta
            t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return None
        px, py = ox + t0 * dx, oy + t0 * dy
        col = min(max(int(math.floor((px - self.x0) / cs)), 0), self.ncols - 1)
        row = min(max(int(math.floor((py - self.y0) / cs)), 0), self.nrows - 1)
        inf = math.inf
        next_x = (self.x0 + (col + (dx > 0.0)) * cs - ox) / dx if dx != 0.0 else inf
        next_y = (self.y0 + (row + (dy > 0.0)) * cs - oy) / dy if dy != 0.0 else inf
        delta_x = cs / abs(dx) if dx != 0.0 else inf
        delta_y = cs / abs(dy) if dy != 0.0 else inf
        return col, row, next_x, next_y, delta_x, delta_y, t1

    def ray_cells(self, ox: float, oy: float, dx: float, dy: float,
                  t_max: float) -> Iterator[tuple[int, float]]:
        """(cell key, distance along the ray where it leaves that cell) of every cell the ray
        from (ox, oy) mm along the unit vector (dx, dy) crosses, in order, up to t_max mm."""
        walk = self.ray_walk(ox, oy, dx, dy, t_max)
        if walk is None:
            return
        col, row, next_x, next_y, delta_x, delta_y, t_end = walk
        step_c = 1 if dx > 0.0 else -1
        step_r = 1 if dy > 0.0 else -1
        while True:
            leave = min(next_x, next_y)
            yield row * self.ncols + col, leave
            if leave >= t_end:
                return
            if next_x < next_y:
                col += step_c
                next_x += delta_x
                if not 0 <= col < self.ncols:
                    return
            else:
                row += step_r
                next_y += delta_y
                if not 0 <= row < self.nrows:
                    return
