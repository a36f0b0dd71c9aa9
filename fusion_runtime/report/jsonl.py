"""JSON encoding of run records: dataclasses and numpy values to JSON, JSON lines files.

``inf`` and ``nan`` (no echo, no fresh reading) become ``null``, so every file is strict JSON.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Row", "to_jsonable", "write_jsonl", "read_jsonl"]

#: One JSON object as read back from a file.
Row = dict[str, Any]


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, tuples, numpy scalars -> JSON types; ``inf`` and ``nan`` -> ``None``."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def write_jsonl(path: Path, rows: Iterable[Any]) -> int:
    """Write one JSON object per line (via :func:`to_jsonable`); returns the row count."""
    n = 0
    with path.open("w", encoding="utf-8") as fh:
        for row in rows:
            fh.write(json.dumps(to_jsonable(row), allow_nan=False, separators=(",", ":")))
            fh.write("\n")
            n += 1
    return n


def read_jsonl(path: Path) -> list[Row]:
    """Rows of a JSON lines file; a missing file gives ``[]``.

    Raises:
        ValueError: naming the file and line of a malformed row.
    """
    if not path.exists():
        return []
    rows: list[Row] = []
    with path.open(encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{lineno}: invalid JSON: {exc.msg}") from exc
    return rows
