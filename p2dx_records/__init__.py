"""p2dx_records: what every package's records share, below all of them (no project imports)."""

from __future__ import annotations

from .frozen import quick_init

__all__ = ["quick_init"]
