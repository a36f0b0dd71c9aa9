""".map files as ARIA's ArMap and AMRISim read them: header rules, the sector-cairn corner
convention, which cairn types are obstacles, an AMROffice-style map, and the built-in worlds
rewritten without changing their geometry."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import dump_map, load_map, parse_map
from p2dx_maps.world import World, box_segments
from p2dx_maps.worlds import WORLDS, load_world

DATA = Path(__file__).with_name("data")


def _corner_set(segments: np.ndarray) -> np.ndarray:
    """The distinct start points of a box's edges, rounded to 0.01 mm and sorted."""
    return np.unique(np.round(segments[:, :2], 2), axis=0)


def _rotated(th_deg: float, points: list[tuple[float, float]]) -> np.ndarray:
    """Points (mm) rotated by th_deg about the origin, each one on its own."""
    c, s = math.cos(math.radians(th_deg)), math.sin(math.radians(th_deg))
    return np.array([(c * x - s * y, s * x + c * y) for x, y in points])


def _header(text: str) -> dict[str, str]:
    head = text.split("\nLINES\n")[0].splitlines()[1:]
    return {line.split(":")[0]: line.split(":", 1)[1].strip() for line in head
            if not line.startswith("Cairn") and not line.startswith("MapInfo")}


# ------------------------------------------------------------------------- header rules
def test_dump_without_points_has_no_numpoints_and_has_min_max_pos() -> None:
    world = World("w", np.array([[0, 0, 5000, 0], [0, 2000, 5000, 2500]], float),
                  box_segments(1000, 500, 400, 600), (100.0, 200.0, 0.0), (4000.0, 1000.0))
    text = dump_map(world)
    head = _header(text)
    assert "NumPoints" not in head
    assert head["MinPos"] == "0 0" and head["MaxPos"] == "5000 2500"
    assert head["LineMinPos"] == "0 0" and head["LineMaxPos"] == "5000 2500"
    assert head["NumLines"] == "2"


def test_dump_without_lines_has_no_line_keys() -> None:
    world = World("w", np.zeros((0, 4)), box_segments(1000, 500, 400, 600), (0.0, 0.0, 0.0))
    head = _header(dump_map(world))
    assert not {"NumLines", "LineMinPos", "LineMaxPos", "NumPoints"} & set(head)
    assert head["MinPos"] == "0 0" and head["MaxPos"] == "1200 800"


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_builtin_files_follow_the_aria_header_rules(name: str) -> None:
    text = Path(WORLDS[name]).read_text()
    assert "NumPoints" not in text
    assert "MinPos: " in text and "MaxPos: " in text
    assert "NumLines: 0" not in text


# ------------------------------------------------------------------- sector convention
def test_rotated_sector_read_in_the_aria_frame() -> None:
    # Corners rotate about the map origin; the cairn's own x, y (here far away) are unused.
    text = '2D-Map\nCairn: BoxObstacle -9000 9000 30 "" ICON "b" 1000 0 1400 400\nLINES\n'
    world = parse_map(text)
    want = _rotated(30, [(1000, 0), (1400, 0), (1400, 400), (1000, 400)])
    np.testing.assert_allclose(_corner_set(world.obstacles), np.unique(np.round(want, 2), axis=0))


def test_dump_writes_corners_in_the_aria_frame() -> None:
    # A 400 x 200 box centred at map (0, 1000), heading 90 deg: in the frame rotated by 90 deg
    # its centre is (1000, 0), so the corners are (800, -100) and (1200, 100).
    world = World("w", np.zeros((0, 4)), box_segments(0, 1000, 400, 200, math.pi / 2))
    cairns = [ln for ln in dump_map(world).splitlines() if ln.startswith("Cairn: BoxObstacle")]
    assert len(cairns) == 1
    assert cairns[0].split()[4] == "90"
    assert cairns[0].split()[-4:] == ["800", "-100", "1200", "100"]


def test_rotated_boxes_round_trip_within_a_millimetre() -> None:
    boxes = [box_segments(3000, 1200, 500, 300, math.radians(30)),
             box_segments(-2500, 700, 400, 400, math.radians(-70.5)),
             box_segments(1000, -800, 600, 200)]
    world = World("rt", np.array([[0, 0, 5000, 0]], float), np.concatenate(boxes))
    back = parse_map(dump_map(world))
    assert back.obstacles.shape == world.obstacles.shape
    for k in range(3):
        got = _corner_set(back.obstacles[4 * k:4 * k + 4])
        want = _corner_set(world.obstacles[4 * k:4 * k + 4])
        np.testing.assert_allclose(got, want, atol=1.0)


# ---------------------------------------------------------------------- obstacle types
@pytest.mark.parametrize(("mapinfo", "kind", "solid"), [
    ("", "Sim.BoxObstacle", True),
    ("", "BoxObstacle", True),
    ("", "Table", False),
    ("MapInfo: SectorType Name=Table Sim.Obstacle=yes", "Table", True),
    ('MapInfo: SectorType "Name=Table" "Label=T" Sim.Obstacle=true', "Table", True),
    ("MapInfo: SectorType Name=Sim.BoxObstacle Label=B Sim.Obstacle=no", "Sim.BoxObstacle", False),
    ("MapInfo: SectorType Name=BoxObstacle Sim.Obstacle=false", "BoxObstacle", False),
    ("MapInfo: SectorType Name=Table Sim.Obstacle=no", "Table", False),
    ("MapInfo: SectorType Name=Other Sim.Obstacle=yes", "Table", False),
])
def test_which_cairn_types_are_obstacles(mapinfo: str, kind: str, solid: bool) -> None:
    cairn = f'Cairn: {kind} 0 0 0 "" ICON "x" 100 100 300 300'
    for text in (f"2D-Map\n{mapinfo}\n{cairn}\nLINES\n", f"2D-Map\n{cairn}\n{mapinfo}\nLINES\n"):
        world = parse_map(text)
        assert len(world.obstacles) == (4 if solid else 0), text


def test_non_obstacle_cairns_may_carry_any_data() -> None:
    text = '2D-Map\nCairn: Label 10 20 0 "" ICON "hello" some words here\nLINES\n0 0 1 0\n'
    assert len(parse_map(text).obstacles) == 0


# ------------------------------------------------------------------ AMROffice-style map
def test_amroffice_style_map_geometry() -> None:
    world = load_map(DATA / "amroffice_like.map")
    # Dock is the start; its heading is degrees in the file.
    assert world.start == pytest.approx((-1000.0, -2000.0, math.radians(-91.9)))
    assert world.goal == (2000.0, 2000.0)  # the first Goal
    # 4 lines + 3 points as squares of side Resolution (100 mm).
    assert world.walls.shape == (4 + 3 * 4, 4)
    np.testing.assert_array_equal(world.walls[:4], [[-2000, -3000, 3000, -3000],
                                                    [3000, -3000, 3000, 3000],
                                                    [3000, 3000, -2000, 3000],
                                                    [-2000, 3000, -2000, -3000]])
    np.testing.assert_allclose(_corner_set(world.walls[4:8]),
                               [[-50, 2450], [-50, 2550], [50, 2450], [50, 2550]])
    # Obstacles: the rotated Sim.BoxObstacle, the Crate (Sim.Obstacle=yes) and the
    # BoxObstacle; not the Rug (Sim.Obstacle=no), not the ForbiddenLine.
    assert world.obstacles.shape == (12, 4)
    boxes = [_corner_set(world.obstacles[4 * k:4 * k + 4]) for k in range(3)]
    sim_box = _rotated(30, [(1000, 0), (1400, 0), (1400, 400), (1000, 400)])
    np.testing.assert_allclose(boxes[0], np.unique(np.round(sim_box, 2), axis=0))
    np.testing.assert_allclose(boxes[1], [[-500, -1500], [-500, -1300], [-300, -1500],
                                          [-300, -1300]])
    np.testing.assert_allclose(boxes[2], [[2000, -500], [2000, -100], [2400, -500],
                                          [2400, -100]])
    # The forbidden line is not solid: a ray across it reaches the west wall.
    dist = world.raycast(np.array([[0.0, 1000.0]]), np.array([math.pi]), 5000.0)
    assert dist[0] == pytest.approx(2000.0)
    # The rug is not solid: a ray through it reaches the south wall.
    dist = world.raycast(np.array([[1000.0, 0.0]]), np.array([-math.pi / 2]), 5000.0)
    assert dist[0] == pytest.approx(3000.0)


# ------------------------------------------------------------------- built-in worlds
@pytest.mark.parametrize("name", sorted(WORLDS))
def test_builtin_geometry_unchanged_by_the_rewrite(name: str) -> None:
    """Segments as loaded before the files moved to the ARIA corner convention."""
    before = json.loads((DATA / "builtin_geometry_before.json").read_text())[name]
    world = load_world(name)
    np.testing.assert_array_equal(world.walls, np.array(before["walls"]).reshape(-1, 4))
    np.testing.assert_allclose(world.obstacles, np.array(before["obstacles"]).reshape(-1, 4),
                               atol=1e-9)
    assert world.start == pytest.approx(tuple(before["start"]))
    assert world.goal == (tuple(before["goal"]) if before["goal"] else None)


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_builtin_worlds_round_trip_through_dump_map(name: str) -> None:
    world = load_world(name)
    back = parse_map(dump_map(world))
    np.testing.assert_array_equal(back.walls, world.walls)
    np.testing.assert_allclose(back.obstacles, world.obstacles, atol=1e-9)
