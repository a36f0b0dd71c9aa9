"""Occupancy grids in the files of ROS's map_server: a binary PGM image and a YAML description.

This is what ``ros2 run nav2_map_server map_saver_cli`` writes and what ``map_server`` and
RViz read, so a grid saved here opens in the tools a Nav2 user already has. The values follow
map_saver's "trinary" mode: a cell more likely occupied than ``occupied_thresh`` (0.65) is
black (0), one less likely than ``free_thresh`` white (254), anything else, and every unknown
cell, grey (205). ``free_thresh`` is 0.196, ROS 1 map_saver's value: grey reads back as
occupancy 50/255 = 0.196, which is then not below it, so a reader that compares strictly, as
map_server does, reads grey as unknown. The image's first row is the grid's top edge
(largest y), as in an image; the YAML's ``origin`` is the world pose of the lower-left corner
(m, m, rad).

Cells in memory are as nav_msgs/OccupancyGrid holds them: signed bytes, rows from the grid's
lower edge, -1 unknown, else percent occupied (0–100).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["OccupancyImage", "write_occupancy", "read_occupancy"]

_OCCUPIED_THRESH = 0.65
_FREE_THRESH = 0.196
_BLACK, _WHITE, _GREY = 0, 254, 205


@dataclass(frozen=True, slots=True)
class OccupancyImage:
    """A grid read back from a PGM + YAML pair: ``cells[row, col]`` rows from the lower edge,
    -1 unknown, 0 free, 100 occupied (the trinary file keeps no finer value); each cell
    ``resolution_mm`` square, cell (0, 0)'s lower-left corner at ``origin_mm``."""

    cells: npt.NDArray[np.int8]
    resolution_mm: float
    origin_mm: tuple[float, float]


def write_occupancy(stem: Path, cells: npt.NDArray[np.int8], resolution_mm: float,
                    origin_mm: tuple[float, float]) -> tuple[Path, Path]:
    """Write ``stem``.pgm and ``stem``.yaml for ``cells`` (rows from the lower edge, -1
    unknown, else percent occupied). Returns the two paths."""
    if cells.ndim != 2 or not cells.size:
        raise ValueError(f"an occupancy grid needs rows and columns, got shape {cells.shape}")
    if not resolution_mm > 0.0:
        raise ValueError(f"resolution must be positive, got {resolution_mm}")
    values = cells.astype(np.int16)
    image = np.full(values.shape, _GREY, dtype=np.uint8)
    known = values >= 0
    image[known & (values > 100 * _OCCUPIED_THRESH)] = _BLACK
    image[known & (values < 100 * _FREE_THRESH)] = _WHITE
    image = image[::-1]  # the image's first row is the top edge
    stem = Path(stem)
    pgm, yaml = stem.with_suffix(".pgm"), stem.with_suffix(".yaml")
    height, width = len(image), len(image[0])
    pgm.write_bytes(f"P5\n{width} {height}\n255\n".encode("ascii") + image.tobytes())
    origin = [origin_mm[0] / 1000.0, origin_mm[1] / 1000.0, 0.0]
    yaml.write_text(
        f"image: {pgm.name}\n"
        "mode: trinary\n"
        f"resolution: {resolution_mm / 1000.0:g}\n"
        f"origin: {json.dumps(origin)}\n"
        "negate: 0\n"
        f"occupied_thresh: {_OCCUPIED_THRESH:g}\n"
        f"free_thresh: {_FREE_THRESH:g}\n", encoding="utf-8")
    return pgm, yaml


def _yaml_fields(text: str, path: Path) -> dict[str, str]:
    """The ``key: value`` lines of a flat map_server YAML file."""
    fields: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise ValueError(f"{path}:{n}: expected 'key: value', got {line!r}")
        fields[key.strip()] = value.strip().strip("'\"")
    return fields


def _pgm(data: bytes, path: Path) -> npt.NDArray[np.uint8]:
    """The pixels of a binary (P5) 8-bit PGM image, comments allowed in the header."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        if end == pos:
            raise ValueError(f"{path}: the PGM header ends early")
        tokens.append(data[pos:end])
        pos = end
    magic, w, h, maxval = tokens
    if magic != b"P5" or int(maxval) != 255:
        raise ValueError(f"{path}: only binary 8-bit PGM (P5, maxval 255) is read, got "
                         f"{magic.decode(errors='replace')} with maxval {int(maxval)}")
    width, height = int(w), int(h)
    pixels = data[pos + 1:pos + 1 + width * height]
    if len(pixels) != width * height:
        raise ValueError(f"{path}: {len(pixels)} pixels for a {width} x {height} image")
    return np.frombuffer(pixels, dtype=np.uint8).reshape(height, width)


def read_occupancy(yaml_path: Path) -> OccupancyImage:
    """Read a map_server YAML file and its PGM image (trinary or plain thresholds, negate
    honoured). Raises ValueError naming the file for anything it cannot read."""
    yaml_path = Path(yaml_path)
    fields = _yaml_fields(yaml_path.read_text(encoding="utf-8"), yaml_path)
    try:
        image_path = yaml_path.parent / fields["image"]
        resolution_m = float(fields["resolution"])
        origin = json.loads(fields["origin"])
        occupied = float(fields.get("occupied_thresh", _OCCUPIED_THRESH))
        free = float(fields.get("free_thresh", _FREE_THRESH))
        negate = int(fields.get("negate", "0"))
    except KeyError as exc:
        raise ValueError(f"{yaml_path}: no {exc.args[0]!r}") from exc
    except ValueError as exc:
        raise ValueError(f"{yaml_path}: {exc}") from exc
    if not (resolution_m > 0.0 and math.isfinite(resolution_m)):
        raise ValueError(f"{yaml_path}: resolution must be positive, got {resolution_m}")
    pixels = _pgm(image_path.read_bytes(), image_path)[::-1].astype(np.float64)
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0  # probability of occupied
    cells = np.full(pixels.shape, -1, dtype=np.int8)
    cells[p > occupied] = 100
    cells[p < free] = 0
    return OccupancyImage(cells, resolution_m * 1000.0,
                          (float(origin[0]) * 1000.0, float(origin[1]) * 1000.0))
