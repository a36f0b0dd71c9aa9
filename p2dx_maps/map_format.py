"""ARIA / MobileSim / AMRISim ``.map`` files <-> World: ``load_map``, ``parse_map``,
``dump_map`` and ``MapFormatError``. Walls come from LINES (and DATA points as small squares);
start and goal from RobotHome / Dock and Goal cairns (every such cairn is kept as a named
``Place``, its name being the cairn's label); forbidden lines from ``ForbiddenLine`` cairns
(kept apart from the walls: they are not solid); obstacles from sector cairns of the types
``Sim.BoxObstacle``, ``BoxObstacle`` and any type a ``MapInfo:`` line marks
``Sim.Obstacle=yes``. Sector corners follow ARIA: map coordinates in a frame rotated by the
cairn's heading about the map origin (see docs/world.md). Lengths in mm, angles in degrees
in the file."""

from __future__ import annotations

import math
import shlex
from collections.abc import Callable
from pathlib import Path

import numpy as np

from p2dx_maps.world import FloatArray, Place, World, box_segments

__all__ = ["MapFormatError", "load_map", "parse_map", "dump_map", "OBSTACLE_CAIRN_TYPE",
           "BUILTIN_OBSTACLE_TYPES", "sector_box"]

OBSTACLE_CAIRN_TYPE = "BoxObstacle"
BUILTIN_OBSTACLE_TYPES = frozenset({"Sim.BoxObstacle", OBSTACLE_CAIRN_TYPE})
"""Sector cairn types that are obstacles unless a MapInfo line says ``Sim.Obstacle=no``."""
# Sim.Obstacle=yes must stay the last attribute: AMRISim only honours the last one it reads.
_OBSTACLE_MAPINFO = (f"MapInfo: SectorType Name={OBSTACLE_CAIRN_TYPE} Label=Sim_BoxObstacle "
                     "Sim.Obstacle=yes")
_HEADER_PREFIX = "2D-Map"
# load_map's worlds by (text, name, description), least recently used first
_PARSED: dict[tuple[str, str, str], World] = {}
_PARSED_MAX = 8
_DEFAULT_RESOLUTION_MM = 50.0
_START_CAIRNS = ("RobotHome", "Dock")
_GOAL_CAIRNS = ("Goal", "GoalWithHeading")
_FORBIDDEN_LINE = "ForbiddenLine"
_PLACE_INFO_TYPES = ("DockType", "GoalType")  # MapInfo kinds that declare more place types
_YES = ("yes", "true")
_NO = ("no", "false")


class MapFormatError(ValueError):
    """A malformed .map file; the message names the file, the line number and the problem."""

    def __init__(self, source: str, line_no: int, problem: str) -> None:
        super().__init__(f"{source}:{line_no}: {problem}")
        self.source = source
        self.line_no = line_no
        self.problem = problem


def sector_box(th_deg: float, x1: float, y1: float, x2: float, y2: float) -> FloatArray:
    """The 4 edges (4, 4) mm of a sector cairn's box, as ARIA and AMRISim place it.

    (x1, y1) and (x2, y2) are opposite corners in mm, in a frame rotated by th_deg about the
    map origin: the box centre is the corners' midpoint rotated by th_deg, its sides are
    |x2 - x1| and |y2 - y1|, its heading th_deg. The cairn's own x, y play no part.
    """
    uc, vc = (x1 + x2) / 2.0, (y1 + y2) / 2.0
    th = math.radians(th_deg)
    c, s = math.cos(th), math.sin(th)
    return box_segments(c * uc - s * vc, s * uc + c * vc, abs(x2 - x1), abs(y2 - y1), th)


def _rotated_line(th_deg: float, x1: float, y1: float, x2: float, y2: float) -> list[float]:
    """A line cairn's ends (mm), given like sector corners in a frame rotated by th_deg about
    the map origin, in map coordinates."""
    th = math.radians(th_deg)
    c, s = math.cos(th), math.sin(th)
    return [c * x1 - s * y1, s * x1 + c * y1, c * x2 - s * y2, s * x2 + c * y2]


class _Parser:
    """Line-by-line state: current section and collected geometry."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.section = "header"
        self.lines: list[tuple[float, float, float, float]] = []
        self.points: list[tuple[float, float]] = []
        # (type, th deg, type-specific tokens, line number) of every cairn; obstacles are
        # resolved at the end because a MapInfo line may follow the cairns it describes.
        self.cairns: list[tuple[str, float, list[str], int]] = []
        self.obstacle_flags: dict[str, bool] = {}  # type -> MapInfo Sim.Obstacle
        self.start: tuple[float, float, float] | None = None
        self.goal: tuple[float, float] | None = None
        self.places: list[Place] = []  # every cairn; filtered to places at the end
        self.place_types = set(_START_CAIRNS + _GOAL_CAIRNS)  # + MapInfo DockType/GoalType names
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
        self.places.append(Place(kind, tokens[6], x, y, th))
        self.cairns.append((kind, th, tokens[7:], line_no))

    def key_mapinfo(self, rest: str, line_no: int) -> None:
        """``MapInfo: SectorType Name=T ... Sim.Obstacle=yes|no``: whether type T is solid.
        ``MapInfo: DockType Name=T`` / ``GoalType Name=T``: cairns of type T are named places too.
        Other lines are kept for nothing."""
        try:
            tokens = shlex.split(rest)
        except ValueError as exc:
            raise self.fail(line_no, f"MapInfo: {exc}") from None
        attrs = dict(tok.split("=", 1) for tok in tokens[1:] if "=" in tok)
        name = attrs.get("Name")
        if name and tokens and tokens[0] in _PLACE_INFO_TYPES:
            self.place_types.add(name)
        flag = attrs.get("Sim.Obstacle", "").lower()
        if name and flag in _YES + _NO:
            self.obstacle_flags[name] = flag in _YES

    def is_obstacle_type(self, kind: str) -> bool:
        """Sim.BoxObstacle / BoxObstacle, or a type marked Sim.Obstacle=yes; =no wins."""
        return self.obstacle_flags.get(kind, kind in BUILTIN_OBSTACLE_TYPES)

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
        if key == "MapInfo":
            self.key_mapinfo(rest, line_no)
            return
        handler = _KEY_HANDLERS.get(_strip_sensor(key))
        if handler is not None:
            handler(self, rest.split(), line_no, key)

    def world(self, name: str, description: str) -> World:
        walls: list[FloatArray] = [np.array(self.lines, dtype=np.float64).reshape(-1, 4)]
        walls += [box_segments(x, y, self.resolution, self.resolution) for x, y in self.points]
        boxes, forbidden = [], []
        for kind, th, extra, line_no in self.cairns:
            if self.is_obstacle_type(kind):
                x1, y1, x2, y2 = self.numbers(extra, 4, line_no, f"Cairn {kind} corners")
                boxes.append(sector_box(th, x1, y1, x2, y2))
            elif kind == _FORBIDDEN_LINE:
                x1, y1, x2, y2 = self.numbers(extra, 4, line_no, f"Cairn {kind} ends")
                forbidden.append(_rotated_line(th, x1, y1, x2, y2))
        obstacles = (np.concatenate(boxes) if boxes else np.zeros((0, 4), dtype=np.float64))
        return World(name=name, walls=np.concatenate(walls), obstacles=obstacles,
                     start=self.start or (0.0, 0.0, 0.0), goal=self.goal,
                     description=description,
                     places=tuple(p for p in self.places if p.kind in self.place_types),
                     forbidden=np.array(forbidden, dtype=np.float64).reshape(-1, 4))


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

    The file is read every time; a text this process parsed recently (with the same name and
    description) gives the same World object back, indexes and tables built: a study runs one
    map many times, and parsing it and building its tables costs a few percent of a mission.
    A World never changes once built, so sharing it changes no answer.

    Raises MapFormatError (a ValueError) for malformed content, OSError if unreadable.
    """
    p = Path(path)
    text = p.read_text(encoding="ascii", errors="replace")
    key = (text, p.stem, description)
    world = _PARSED.get(key)
    if world is None:
        world = parse_map(text, str(p), p.stem, description)
        _PARSED[key] = world
        while len(_PARSED) > _PARSED_MAX:
            del _PARSED[next(iter(_PARSED))]  # the least recently used
    else:
        _PARSED[key] = _PARSED.pop(key)  # now the most recently used
    return world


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


def _fmt_deg(value: float) -> str:
    """An angle in degrees, to 1e-4 deg (ARIA keeps sector headings precise: they rotate the
    corners about the map origin)."""
    return format(round(value, 4) + 0.0, "g")


def dump_map(world: World) -> str:
    """The world as 2D-Map text that ARIA's ArMap (and so AMRISim, MobileSim, Mapper3) loads.

    Walls go in LINES; start/goal become RobotHome/Goal cairns; every 4 obstacle segments
    become one BoxObstacle sector cairn (obstacles must be boxes, e.g. made with
    box_segments), its corners in ARIA's frame rotated by the box heading about the map
    origin, and its x, y the box centre (informative only). ``MinPos``/``MaxPos`` bound all
    geometry; ``NumLines``/``LineMinPos``/``LineMaxPos`` appear only when there are lines and
    there is never a ``NumPoints`` line (ARIA rejects a count of 0). Coordinates are rounded to
    whole mm, box headings to 1e-4 deg.
    """
    walls = world.walls
    xmin, ymin, xmax, ymax = world.bounds
    out = ["2D-Map",
           f"MinPos: {_fmt(math.floor(xmin))} {_fmt(math.floor(ymin))}",
           f"MaxPos: {_fmt(math.ceil(xmax))} {_fmt(math.ceil(ymax))}"]
    if len(walls):
        xs, ys = walls[:, [0, 2]], walls[:, [1, 3]]
        out += [f"LineMinPos: {_fmt(xs.min())} {_fmt(ys.min())}",
                f"LineMaxPos: {_fmt(xs.max())} {_fmt(ys.max())}",
                f"NumLines: {len(walls)}"]
    out += [f"Resolution: {_fmt(_DEFAULT_RESOLUTION_MM)}", _OBSTACLE_MAPINFO]
    sx, sy, sth = world.start
    out.append(f'Cairn: RobotHome {_fmt(sx)} {_fmt(sy)} {_fmt(math.degrees(sth))} "" ICON "start"')
    if world.goal is not None:
        out.append(f'Cairn: Goal {_fmt(world.goal[0])} {_fmt(world.goal[1])} 0 "" ICON "goal"')
    for k, (cx, cy, wx, wy, th) in enumerate(_obstacle_boxes(world.obstacles), start=1):
        th_deg = float(_fmt_deg(th))
        c, s = math.cos(math.radians(th_deg)), math.sin(math.radians(th_deg))
        uc, vc = c * cx + s * cy, -s * cx + c * cy  # the centre in the rotated frame
        corners = (uc - wx / 2, vc - wy / 2, uc + wx / 2, vc + wy / 2)
        out.append(f'Cairn: {OBSTACLE_CAIRN_TYPE} {_fmt(cx)} {_fmt(cy)} {_fmt_deg(th_deg)} "" '
                   f'ICON "box{k}" ' + " ".join(_fmt(v) for v in corners))
    out.append("LINES")
    out += [" ".join(_fmt(v) for v in seg) for seg in walls]
    out.append("DATA")
    return "\n".join(out) + "\n"
