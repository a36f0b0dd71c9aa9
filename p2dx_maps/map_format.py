"""ARIA / MobileSim ``.map`` files <-> World: ``load_map``, ``parse_map``, ``dump_map`` and
``MapFormatError``. Walls come from LINES (and DATA points as small squares); start and goal
from RobotHome / Goal cairns; obstacles from ``BoxObstacle`` sector cairns (see docs/world.md)."""

from __future__ import annotations

import math
import shlex
from collections.abc import Callable
from pathlib import Path

import numpy as np

from p2dx_maps.world import FloatArray, World, box_segments

__all__ = ["MapFormatError", "load_map", "parse_map", "dump_map", "OBSTACLE_CAIRN_TYPE"]

OBSTACLE_CAIRN_TYPE = "BoxObstacle"
_OBSTACLE_MAPINFO = (f"MapInfo: SectorType Name={OBSTACLE_CAIRN_TYPE} Label=Sim_BoxObstacle "
                     "Sim.Obstacle=yes")
_HEADER_PREFIX = "2D-Map"
_DEFAULT_RESOLUTION_MM = 50.0
_START_CAIRNS = ("RobotHome", "Dock")
_GOAL_CAIRNS = ("Goal", "GoalWithHeading")


class MapFormatError(ValueError):
    """A malformed .map file; the message names the file, the line number and the problem."""

    def __init__(self, source: str, line_no: int, problem: str) -> None:
        super().__init__(f"{source}:{line_no}: {problem}")
        self.source = source
        self.line_no = line_no
        self.problem = problem


class _Parser:
    """Line-by-line state: current section and collected geometry."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.section = "header"
        self.lines: list[tuple[float, float, float, float]] = []
        self.points: list[tuple[float, float]] = []
        self.obstacles: list[FloatArray] = []
        self.start: tuple[float, float, float] | None = None
        self.goal: tuple[float, float] | None = None
        self.resolution = _DEFAULT_RESOLUTION_MM

    def fail(self, line_no: int, problem: str) -> MapFormatError:
        return MapFormatError(self.source, line_no, problem)

    def numbers(self, tokens: list[str], count: int, line_no: int, what: str) -> list[float]:
        if len(tokens) < count:
            raise self.fail(line_no, f"{what}: expected {count} numbers, got {len(tokens)}")
        out: list[float] = []
        for tok in tokens[:count]:
            try:
                value = float(tok)
            except ValueError:
                raise self.fail(line_no, f"{what}: bad number {tok!r}") from None
            if not math.isfinite(value):
                raise self.fail(line_no, f"{what}: non-finite number {tok!r}")
            out.append(value)
        return out

    # ------------------------------------------------------------------ header keys
    def key_pair(self, tokens: list[str], line_no: int, key: str) -> None:
        self.numbers(tokens, 2, line_no, key)

    def key_count(self, tokens: list[str], line_no: int, key: str) -> None:
        (value,) = self.numbers(tokens, 1, line_no, key)
        if value < 0 or value != int(value):
            raise self.fail(line_no, f"{key}: expected a non-negative integer, got {tokens[0]!r}")

    def key_resolution(self, tokens: list[str], line_no: int, key: str) -> None:
        (value,) = self.numbers(tokens, 1, line_no, key)
        if value <= 0:
            raise self.fail(line_no, f"{key}: must be > 0 mm, got {tokens[0]!r}")
        self.resolution = value

    def key_cairn(self, rest: str, line_no: int) -> None:
        try:
            tokens = shlex.split(rest)
        except ValueError as exc:
            raise self.fail(line_no, f"Cairn: {exc}") from None
        if len(tokens) < 7:
            raise self.fail(line_no, f"Cairn: expected type x y th name icon label, got {rest!r}")
        kind = tokens[0]
        x, y, th = self.numbers(tokens[1:4], 3, line_no, f"Cairn {kind}")
        if kind in _START_CAIRNS and self.start is None:
            self.start = (x, y, math.radians(th))
        elif kind in _GOAL_CAIRNS and self.goal is None:
            self.goal = (x, y)
        elif kind == OBSTACLE_CAIRN_TYPE:
            x1, y1, x2, y2 = self.numbers(tokens[7:], 4, line_no, f"Cairn {kind} corners")
            # Sector corners are in the cairn frame: pose (x, y) plus rotation th.
            cx, cy = (x1 + x2) / 2.0, (y1 + y2) / 2.0
            c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
            self.obstacles.append(box_segments(x + c * cx - s * cy, y + s * cx + c * cy,
                                               abs(x2 - x1), abs(y2 - y1), math.radians(th)))

    # ------------------------------------------------------------------ one line
    def feed(self, raw: str, line_no: int) -> None:
        text = raw.strip()
        if not text or text.startswith(("#", ";")):
            return
        if text == "LINES" or text.endswith("_LINES"):
            self.section = "lines"
            return
        if text == "DATA" or text.endswith("_DATA"):
            self.section = "data"
            return
        if self.section == "lines":
            x1, y1, x2, y2 = self.numbers(text.split(), 4, line_no, "LINES entry")
            if len(text.split()) != 4:
                raise self.fail(line_no, f"LINES entry: expected 4 numbers, got {text!r}")
            self.lines.append((x1, y1, x2, y2))
            return
        if self.section == "data":
            if len(text.split()) != 2:
                raise self.fail(line_no, f"DATA entry: expected 2 numbers, got {text!r}")
            x, y = self.numbers(text.split(), 2, line_no, "DATA entry")
            self.points.append((x, y))
            return
        key, sep, rest = text.partition(":")
        if not sep:
            raise self.fail(line_no, f"expected 'Key: values' in the header, got {text!r}")
        if key == "Cairn":
            self.key_cairn(rest, line_no)
            return
        handler = _KEY_HANDLERS.get(_strip_sensor(key))
        if handler is not None:
            handler(self, rest.split(), line_no, key)

    def world(self, name: str, description: str) -> World:
        walls: list[FloatArray] = [np.array(self.lines, dtype=np.float64).reshape(-1, 4)]
        walls += [box_segments(x, y, self.resolution, self.resolution) for x, y in self.points]
        obstacles = (np.concatenate(self.obstacles) if self.obstacles
                     else np.zeros((0, 4), dtype=np.float64))
        return World(name=name, walls=np.concatenate(walls), obstacles=obstacles,
                     start=self.start or (0.0, 0.0, 0.0), goal=self.goal,
                     description=description)


_KeyHandler = Callable[[_Parser, list[str], int, str], None]
_KEY_HANDLERS: dict[str, _KeyHandler] = {
    "MinPos": _Parser.key_pair,
    "MaxPos": _Parser.key_pair,
    "LineMinPos": _Parser.key_pair,
    "LineMaxPos": _Parser.key_pair,
    "NumPoints": _Parser.key_count,
    "NumLines": _Parser.key_count,
    "Resolution": _Parser.key_resolution,
}


def _strip_sensor(key: str) -> str:
    """'laserLineMinPos' -> 'LineMinPos' (2D-Map-Ex per-sensor keys)."""
    for known in sorted(_KEY_HANDLERS, key=len, reverse=True):
        if key.endswith(known):
            return known
    return key


def parse_map(text: str, source: str = "<string>", name: str = "map",
              description: str = "") -> World:
    """Parse .map text into a World. Raises MapFormatError naming source and line."""
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith(_HEADER_PREFIX):
        first = lines[0].strip() if lines else ""
        raise MapFormatError(source, 1, f"expected a '2D-Map' header line, got {first!r}")
    parser = _Parser(source)
    for line_no, raw in enumerate(lines[1:], start=2):
        parser.feed(raw, line_no)
    return parser.world(name, description)


def load_map(path: str | Path, description: str = "") -> World:
    """Read an ARIA .map file; the world is named after the file stem.

    Raises MapFormatError (a ValueError) for malformed content, OSError if unreadable.
    """
    p = Path(path)
    return parse_map(p.read_text(encoding="ascii", errors="replace"), str(p), p.stem,
                     description)


def _fmt(value: float) -> str:
    return str(int(round(value)))


def _obstacle_boxes(obstacles: FloatArray) -> list[tuple[float, float, float, float, float]]:
    """Group obstacle segments 4 at a time into (cx, cy, size_x, size_y, theta_deg) boxes."""
    boxes = []
    for i in range(0, len(obstacles) - len(obstacles) % 4, 4):
        quad = obstacles[i:i + 4]
        pts = quad[:, 0:2]
        cx, cy = pts.mean(axis=0)
        e0 = quad[0, 2:4] - quad[0, 0:2]
        e1 = quad[1, 2:4] - quad[1, 0:2]
        theta = math.degrees(math.atan2(e0[1], e0[0]))
        boxes.append((float(cx), float(cy), float(np.hypot(*e0)), float(np.hypot(*e1)), theta))
    return boxes


def dump_map(world: World) -> str:
    """The world as 2D-Map text: walls in LINES, start/goal as RobotHome/Goal cairns, every
    4 obstacle segments as one BoxObstacle sector cairn (obstacles must be boxes, e.g. made
    with box_segments). Coordinates are rounded to whole mm."""
    walls = world.walls
    out = ["2D-Map"]
    if len(walls):
        xs, ys = walls[:, [0, 2]], walls[:, [1, 3]]
        out += [f"LineMinPos: {_fmt(xs.min())} {_fmt(ys.min())}",
                f"LineMaxPos: {_fmt(xs.max())} {_fmt(ys.max())}"]
    out += [f"NumLines: {len(walls)}", "NumPoints: 0", f"Resolution: {_fmt(_DEFAULT_RESOLUTION_MM)}"]
    out.append(_OBSTACLE_MAPINFO)
    sx, sy, sth = world.start
    out.append(f'Cairn: RobotHome {_fmt(sx)} {_fmt(sy)} {_fmt(math.degrees(sth))} "" ICON "start"')
    if world.goal is not None:
        out.append(f'Cairn: Goal {_fmt(world.goal[0])} {_fmt(world.goal[1])} 0 "" ICON "goal"')
    for k, (cx, cy, wx, wy, th) in enumerate(_obstacle_boxes(world.obstacles), start=1):
        out.append(f'Cairn: {OBSTACLE_CAIRN_TYPE} {_fmt(cx)} {_fmt(cy)} {_fmt(th)} "" ICON '
                   f'"box{k}" {_fmt(-wx / 2)} {_fmt(-wy / 2)} {_fmt(wx / 2)} {_fmt(wy / 2)}')
    out.append("LINES")
    out += [" ".join(_fmt(v) for v in seg) for seg in walls]
    out.append("DATA")
    return "\n".join(out) + "\n"
