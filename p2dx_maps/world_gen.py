"""World builders: the built-in worlds (office, open_room, corridor, cluttered, wall) as code,
a writer for their .map files, and ``random_office(seed)``: seeded staircase offices with
rooms, branches and boxes, re-drawn until a safe route exists. All lengths in mm."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from p2dx_maps.map_format import dump_map
from p2dx_maps.route import NoRouteError, ideal_route
from p2dx_maps.world import FloatArray, World, box_segments

__all__ = ["office", "open_room", "corridor", "cluttered", "wall", "BUILTIN_BUILDERS",
           "write_builtin_maps", "random_office", "OfficeGenConfig", "walled_in_goal"]

Seg = tuple[float, float, float, float]


def _rect_walls(x0: float, y0: float, x1: float, y1: float) -> list[Seg]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def _with_gaps(x0: float, y0: float, x1: float, y1: float,
               gaps: list[tuple[float, float]]) -> list[Seg]:
    """An axis-aligned wall from (x0, y0) to (x1, y1) with gaps [(u0, u1)] in the running
    coordinate (x for horizontal walls, y for vertical ones)."""
    horizontal = y0 == y1
    lo, hi = (x0, x1) if horizontal else (y0, y1)
    cuts = sorted(gaps)
    pieces: list[tuple[float, float]] = []
    cur = lo
    for g0, g1 in cuts:
        if g0 > cur:
            pieces.append((cur, g0))
        cur = max(cur, g1)
    if hi > cur:
        pieces.append((cur, hi))
    if horizontal:
        return [(a, y0, b, y0) for a, b in pieces]
    return [(x0, a, x0, b) for a, b in pieces]


def _boxes(specs: list[tuple[float, float, float, float]]) -> FloatArray:
    if not specs:
        return np.zeros((0, 4))
    return np.concatenate([box_segments(cx, cy, sx, sy) for cx, cy, sx, sy in specs])


def office() -> World:
    """The paper's office: corridor along +x (y = +-1000) from (0, 0), turning at x = 12 m
    into a corridor along +y (x = 11000..13000) up to the goal (12000, 5000); doors into
    rooms, an open 3 m stretch (hall on the left) and two boxes in the way."""
    walls: list[Seg] = []
    walls += _with_gaps(-1000, -1000, 13000, -1000, [(5000, 5900)])           # right side
    walls += _with_gaps(-1000, 1000, 11000, 1000, [(1500, 2400), (6000, 9000)])  # left side
    walls += [(-1000, -1000, -1000, 1000)]                                  # behind start
    walls += [(13000, -1000, 13000, 6000)]                                  # outer wall
    walls += _with_gaps(11000, 1000, 11000, 6000, [(3500, 4400)])           # inner wall
    walls += [(11000, 6000, 13000, 6000)]                                   # beyond goal
    walls += [(1000, 1000, 1000, 4000), (1000, 4000, 4000, 4000), (4000, 4000, 4000, 1000)]
    walls += [(4500, -1000, 4500, -4000), (4500, -4000, 7500, -4000), (7500, -4000, 7500, -1000)]
    walls += [(6000, 1000, 6000, 5000), (6000, 5000, 9000, 5000), (9000, 5000, 9000, 1000)]
    walls += [(11000, 2800, 9300, 2800), (9300, 2800, 9300, 5500), (9300, 5500, 11000, 5500)]
    # Two boxes narrow the x corridor to a 1.4 m pass (first on the left, then on the right), so
    # the robot must leave the centre line twice; each pass leaves room for 400 mm sonar safety.
    boxes = _boxes([(3200, 600, 400, 400), (10000, -600, 400, 400)])
    return World("office", np.array(walls, float), boxes, (0.0, 0.0, 0.0), (12000.0, 5000.0),
                 "L-shaped office of the paper: 12 m + 5 m corridors, doors, open stretch, "
                 "2 boxes")


def open_room() -> World:
    """A 10 x 10 m empty room, start (0, 0) 1 m from its west wall."""
    return World("open_room", np.array(_rect_walls(-1000, -5000, 9000, 5000), float),
                 np.zeros((0, 4)), (0.0, 0.0, 0.0), (8000.0, 3000.0),
                 "10 x 10 m empty room")


def corridor() -> World:
    """A straight 2 m wide, 20 m long corridor along +x."""
    return World("corridor", np.array(_rect_walls(-1000, -1000, 19000, 1000), float),
                 np.zeros((0, 4)), (0.0, 0.0, 0.0), (18000.0, 0.0),
                 "straight corridor, 2 m x 20 m")


def cluttered() -> World:
    """A 10 x 10 m room with six boxes between start and goal."""
    boxes = _boxes([(2500, 700, 600, 600), (3800, -1300, 500, 500), (5300, 1400, 600, 400),
                    (5600, -600, 400, 600), (3500, 3000, 500, 500), (7000, -3000, 600, 600)])
    return World("cluttered", np.array(_rect_walls(-1000, -5000, 9000, 5000), float), boxes,
                 (0.0, 0.0, 0.0), (8000.0, 0.0), "10 x 10 m room with six boxes")


def wall() -> World:
    """One straight 22 m wall 800 mm to the right of the start, open space elsewhere."""
    return World("wall", np.array([(-2000, -800, 20000, -800)], float), np.zeros((0, 4)),
                 (0.0, 0.0, 0.0), (18000.0, 0.0), "one long straight wall (wall following)")


BUILTIN_BUILDERS: dict[str, Callable[[], World]] = {
    "office": office, "open_room": open_room, "corridor": corridor,
    "cluttered": cluttered, "wall": wall,
}


def write_builtin_maps(directory: Path) -> list[Path]:
    """Write every built-in world as <directory>/<name>.map; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, build in BUILTIN_BUILDERS.items():
        path = directory / f"{name}.map"
        path.write_text(dump_map(build()), encoding="ascii")
        paths.append(path)
    return paths


# ----------------------------------------------------------------------- random offices
@dataclass(frozen=True, slots=True)
class OfficeGenConfig:
    """Random office parameters (mm): corridor half width, leg count/length ranges, rooms,
    boxes and the route check (robot radius, required side clearance, grid resolution)."""

    half_width: float = 1000.0
    legs: tuple[int, int] = (2, 4)
    leg_length: tuple[float, float] = (4000.0, 9000.0)
    door_width: float = 900.0
    room_depth: tuple[float, float] = (2500.0, 3500.0)
    room_width: tuple[float, float] = (2500.0, 3500.0)
    branch_length: tuple[float, float] = (2500.0, 4000.0)
    boxes: tuple[int, int] = (1, 3)
    box_size: tuple[float, float] = (400.0, 600.0)
    box_edge_offset: tuple[float, float] = (150.0, 250.0)
    robot_radius: float = 250.0
    side_clearance: float = 300.0
    check_resolution: float = 50.0
    max_attempts: int = 50


@dataclass(frozen=True, slots=True)
class _Leg:
    p0: tuple[float, float]
    p1: tuple[float, float]

    @property
    def d(self) -> tuple[float, float]:
        length = math.dist(self.p0, self.p1)
        return ((self.p1[0] - self.p0[0]) / length, (self.p1[1] - self.p0[1]) / length)

    @property
    def length(self) -> float:
        return math.dist(self.p0, self.p1)

    def at(self, u: float, n: float) -> tuple[float, float]:
        """Point at u mm along the leg and n mm to its left."""
        dx, dy = self.d
        return (self.p0[0] + u * dx - n * dy, self.p0[1] + u * dy + n * dx)


def _rect_of(points: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    return min(xs), min(ys), max(xs), max(ys)


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float],
             margin: float) -> bool:
    return not (a[2] + margin <= b[0] or b[2] + margin <= a[0] or
                a[3] + margin <= b[1] or b[3] + margin <= a[1])


def _draw_office(rng: np.random.Generator, cfg: OfficeGenConfig, name: str) -> World:
    w = cfg.half_width
    n_legs = int(rng.integers(cfg.legs[0], cfg.legs[1] + 1))
    ysign = 1.0 if rng.random() < 0.5 else -1.0
    pts = [(0.0, 0.0)]
    for i in range(n_legs):
        length = float(rng.uniform(*cfg.leg_length))
        x, y = pts[-1]
        pts.append((x + length, y) if i % 2 == 0 else (x, y + ysign * length))
    legs = [_Leg(pts[i], pts[i + 1]) for i in range(n_legs)]
    # Each side wall of a leg runs in leg coordinates [u0, u1]; at a turn the outer side is
    # extended by w and the inner side shortened by w (miter of two 90-degree offsets).
    spans: dict[tuple[int, float], list[float]] = {}
    for i, leg in enumerate(legs):
        for side in (1.0, -1.0):
            u0 = -w
            u1 = leg.length + w
            if i > 0:
                u0 = _turn_extension(legs[i - 1], leg, side, w, at_start=True)
            if i < n_legs - 1:
                u1 = leg.length + _turn_extension(leg, legs[i + 1], side, w, at_start=False)
            spans[(i, side)] = [u0, u1]
    occupied = [_rect_of([leg.at(-w, -w), leg.at(leg.length + w, w)]) for leg in legs]
    gaps: dict[tuple[int, float], list[tuple[float, float]]] = {k: [] for k in spans}
    extra: list[Seg] = []
    for i, leg in enumerate(legs):
        for side in (1.0, -1.0):
            u0, u1 = spans[(i, side)]
            for _ in range(2):
                if rng.random() < 0.5:
                    continue
                branch = rng.random() < 0.3
                width = 2 * w if branch else float(rng.uniform(*cfg.room_width))
                depth = (float(rng.uniform(*cfg.branch_length)) if branch
                         else float(rng.uniform(*cfg.room_depth)))
                lo, hi = u0 + 500.0, u1 - 500.0 - width
                if hi <= lo:
                    continue
                a = float(rng.uniform(lo, hi))
                b = a + width
                corners = [leg.at(a, side * w), leg.at(b, side * (w + depth))]
                rect = _rect_of(corners)
                if any(_overlap(rect, o, 300.0) for o in occupied[:i] + occupied[i + 1:]) or \
                        any(g0 < b + 500 and a - 500 < g1 for g0, g1 in gaps[(i, side)]):
                    continue
                if branch:
                    door = (a, b)
                else:
                    centre = float(rng.uniform(a + 600, b - 600))
                    door = (centre - cfg.door_width / 2, centre + cfg.door_width / 2)
                gaps[(i, side)].append(door)
                occupied.append(rect)
                p_a0, p_a1 = leg.at(a, side * w), leg.at(a, side * (w + depth))
                p_b0, p_b1 = leg.at(b, side * w), leg.at(b, side * (w + depth))
                extra += [(*p_a0, *p_a1), (*p_a1, *p_b1), (*p_b1, *p_b0)]
    walls: list[Seg] = []
    for (i, side), (u0, u1) in spans.items():
        leg = legs[i]
        pieces = _with_gaps(u0, 0.0, u1, 0.0, gaps[(i, side)])
        walls += [(*leg.at(a, side * w), *leg.at(b, side * w)) for a, _, b, _ in pieces]
    first, last = legs[0], legs[-1]
    walls.append((*first.at(-w, -w), *first.at(-w, w)))
    walls.append((*last.at(last.length + w, -w), *last.at(last.length + w, w)))
    walls += extra
    boxes = _draw_boxes(rng, cfg, legs)
    goal = legs[-1].p1
    return World(name, np.array(walls, float), boxes, (0.0, 0.0, 0.0), goal,
                 f"random office, {n_legs} legs")


def _turn_extension(a: _Leg, b: _Leg, side: float, w: float, at_start: bool) -> float:
    """Extension (+w outer side, -w inner side) of a side wall at the turn from leg a to b."""
    ax, ay = a.d
    bx, by = b.d
    left_turn = ax * by - ay * bx > 0
    inner = (side > 0) == left_turn
    ext = -w if inner else w
    return -ext if at_start else ext


def _draw_boxes(rng: np.random.Generator, cfg: OfficeGenConfig, legs: list[_Leg]) -> FloatArray:
    specs: list[FloatArray] = []
    n = int(rng.integers(cfg.boxes[0], cfg.boxes[1] + 1))
    for _ in range(n):
        leg = legs[int(rng.integers(len(legs)))]
        if leg.length < 5000.0:
            continue
        u = float(rng.uniform(2500.0, leg.length - 2500.0))
        size = float(rng.uniform(*cfg.box_size))
        edge = float(rng.uniform(*cfg.box_edge_offset))
        side = 1.0 if rng.random() < 0.5 else -1.0
        cx, cy = leg.at(u, side * (edge + size / 2))
        specs.append(box_segments(cx, cy, size, size))
    return np.concatenate(specs) if specs else np.zeros((0, 4))


def random_office(seed: int, config: OfficeGenConfig | None = None) -> World:
    """A random office (start (0, 0, 0), goal at the end of the last corridor) with a route
    for a robot of config.robot_radius mm keeping >= config.side_clearance mm to every
    solid, obstacles included. Deterministic for a seed. Raises RuntimeError if no such
    world is drawn within config.max_attempts."""
    cfg = config or OfficeGenConfig()
    rng = np.random.default_rng(seed)
    for _attempt in range(cfg.max_attempts):
        world = _draw_office(rng, cfg, f"random_office_{seed}")
        if world.goal is None:
            continue
        try:
            route = ideal_route(world, world.start[:2], world.goal, cfg.robot_radius,
                                include_obstacles=True, resolution_mm=cfg.check_resolution)
        except NoRouteError:
            continue
        if route.min_clearance_mm >= cfg.side_clearance:
            return world
    raise RuntimeError(f"random_office({seed}): no feasible world in {cfg.max_attempts} draws")


def walled_in_goal(world: World, side_mm: float = 1400.0) -> World:
    """``world`` with a closed square room of walls, ``side_mm`` a side, centred on its goal:
    the same building, and a goal no route reaches. Raises ValueError without a goal."""
    if world.goal is None:
        raise ValueError(f"world {world.name} has no goal to wall in")
    gx, gy = world.goal
    walls = np.concatenate((world.walls, box_segments(gx, gy, side_mm, side_mm)))
    return World(f"{world.name}_walled_in", walls, world.obstacles, world.start, world.goal,
                 world.description, world.places, world.forbidden)


if __name__ == "__main__":
    for written in write_builtin_maps(Path(__file__).with_name("worlds")):
        print(written)
