"""Test-side sonar geometry: the p2dx sonar poses of ARCOS.md §6.2 typed as printed, and exact
ray distances along each transducer axis to line segments (independent of sim_device)."""

from __future__ import annotations

import math

import numpy as np

P2DX = (
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
    (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
)


def ray_ranges(x: float, y: float, th: float, segs: list[tuple[float, float, float, float]],
               max_range: float = 5000.0) -> np.ndarray:
    """Exact ray distances (mm) from each transducer along its axis to the segments; inf when
    nothing is hit within ``max_range``. Robot at (x mm, y mm) heading th rad."""
    out = np.full(len(P2DX), math.inf)
    c, s = math.cos(th), math.sin(th)
    for k, (sx, sy, sth) in enumerate(P2DX):
        ox, oy = x + c * sx - s * sy, y + s * sx + c * sy
        a = th + math.radians(sth)
        dx, dy = math.cos(a), math.sin(a)
        best = math.inf
        for x1, y1, x2, y2 in segs:
            ex, ey = x2 - x1, y2 - y1
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            t = ((x1 - ox) * ey - (y1 - oy) * ex) / den
            u = ((x1 - ox) * dy - (y1 - oy) * dx) / den
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        out[k] = best if best < max_range else math.inf
    return out
