"""The service's JSON-lines log of what happened: connects, losses, goals, results, motors,
mode changes. One line per event, flushed at once (rare events, a log a lab reads later)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, TextIO

from fusion_runtime.report.jsonl import to_jsonable

__all__ = ["EventLog"]


class EventLog:
    """Appends ``{"wall": ISO time, "t": service s, "event": kind, ...}`` lines to ``path``
    (nothing without a path). ``recent`` keeps the last events for the status query."""

    def __init__(self, path: Path | None, keep: int = 20) -> None:
        self.path = path
        self._fh: TextIO | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self.count = 0
        self._keep = keep
        self.recent: list[dict[str, Any]] = []

    def write(self, t: float, event: str, **fields: Any) -> None:
        """Log ``event`` at service time ``t`` (s) with its fields."""
        row = {"wall": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "t": round(t, 3), "event": event,
               **fields}
        self.count += 1
        self.recent = [*self.recent[-(self._keep - 1):], row]
        if self._fh is not None:
            self._fh.write(json.dumps(to_jsonable(row), sort_keys=False) + "\n")
            self._fh.flush()

    def close(self) -> None:
        """Close the file. Idempotent."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
