"""Types of the C ray walk and body clearance (p2dx_maps/_raycast.c)."""

from typing import Any

class RayGrid:
    def __init__(self, x0: float, y0: float, x1: float, y1: float, cell_mm: float, ncols: int,
                 nrows: int, margin_mm: float, parallel_eps: float, starts: Any, order: Any,
                 ax: Any, ay: Any, ex: Any, ey: Any, len2: Any) -> None: ...
    def cast(self, ox: float, oy: float, dx: float, dy: float,
             max_range: float) -> tuple[float, float]: ...
    def sonar(self, x: float, y: float, th: float, mounts: list[tuple[float, float, float]],
              discs: list[int], max_range: float, min_range: float) -> list[float]: ...
    def clearance(self, x: float, y: float, theta: float, front: float, rear: float,
                  half_width: float, half_diag: float, reach: float) -> float: ...
