"""ARIA .map loading/dumping on tiny handwritten maps, malformed ones included."""

import math
from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import MapFormatError, dump_map, load_map, parse_map
from p2dx_maps.world import World, box_segments

SMALL = """2D-Map
MinPos: 0 0
MaxPos: 100 100
NumPoints: 1
LineMinPos: -1000 -1000
LineMaxPos: 1000 1000
NumLines: 2
Resolution: 100
Cairn: RobotHome 100 -200 90 "" ICON "home"
Cairn: Goal 900 800 0 "" ICON "The goal"
Cairn: ForbiddenLine 0 0 0 "" ICON "" 0 0 10 10
MapInfo: SectorType Name=BoxObstacle Label=Sim_BoxObstacle Sim.Obstacle=yes
Cairn: BoxObstacle 500 0 0 "" ICON "box1" 250 -100 750 100
SomethingElse: whatever 1 2 3
LINES
-1000 -1000 1000 -1000
-1000 1000 1000 1000
DATA
50 50
"""


def test_small_map_geometry_start_goal_obstacles(tmp_path: Path) -> None:
    path = tmp_path / "small.map"
    path.write_text(SMALL)
    world = load_map(path)
    assert world.name == "small"
    assert world.start == (100.0, -200.0, math.pi / 2)
    assert world.goal == (900.0, 800.0)
    # 2 lines + one DATA point as a 100 mm square (4 edges)
    assert world.walls.shape == (6, 4)
    np.testing.assert_array_equal(world.walls[0], [-1000, -1000, 1000, -1000])
    np.testing.assert_allclose(world.walls[2:], box_segments(50, 50, 100, 100))
    np.testing.assert_allclose(world.obstacles, box_segments(500, 0, 500, 200))
    assert world.segments.shape == (10, 4)


def test_the_same_text_loads_as_the_same_world_and_an_edit_as_a_new_one(tmp_path: Path) -> None:
    first, second = tmp_path / "a" / "small.map", tmp_path / "b" / "small.map"
    for p in (first, second):
        p.parent.mkdir()
        p.write_text(SMALL)
    world = load_map(first)
    assert load_map(first) is world and load_map(second) is world  # same text and name
    assert load_map(first, "another description") is not world
    (tmp_path / "other.map").write_text(SMALL)
    assert load_map(tmp_path / "other.map").name == "other"  # the name is the file's own
    first.write_text(SMALL.replace("Cairn: Goal 900 800", "Cairn: Goal 700 800"))
    edited = load_map(first)  # the file is read again every time
    assert edited is not world and edited.goal == (700.0, 800.0)
    first.write_text(SMALL.replace("Resolution: 100", "Resolution: x"))
    for _ in range(2):  # a malformed text is refused each time, never remembered
        with pytest.raises(MapFormatError, match="small.map"):
            load_map(first)


def test_ex_header_sensor_sections_and_defaults() -> None:
    text = "2D-Map-Ex2\nSources: laser\nlaserLineMinPos: 0 0\nlaser_LINES\n0 0 10 0\n"
    world = parse_map(text, "ex.map")
    assert world.walls.tolist() == [[0, 0, 10, 0]]
    assert world.start == (0.0, 0.0, 0.0) and world.goal is None
    assert len(world.obstacles) == 0


def test_rotated_box_cairn() -> None:
    # ARIA convention: corners rotated by th about the map origin; the cairn x, y are unused.
    text = ('2D-Map\nCairn: BoxObstacle 5 5 90 "" ICON "b" 800 -100 1200 100\nLINES\n')
    world = parse_map(text)
    xs, ys = world.obstacles[:, [0, 2]], world.obstacles[:, [1, 3]]
    assert np.allclose([xs.min(), xs.max(), ys.min(), ys.max()], [-100, 100, 800, 1200])


@pytest.mark.parametrize(("text", "line", "what"), [
    ("2D-Map\nLINES\n0 0 10 0\n0 0 x1 0\n", 4, "bad number 'x1'"),
    ("2D-Map\nLINES\n0 0 10\n", 3, "expected 4 numbers"),
    ("2D-Map\nLINES\n0 0 10 0 5\n", 3, "expected 4 numbers"),
    ("2D-Map\nDATA\n1 2 3\n", 3, "DATA entry"),
    ("2D-Map\nResolution: fine\n", 2, "bad number 'fine'"),
    ("2D-Map\nResolution: -5\n", 2, "must be > 0"),
    ("2D-Map\nNumLines: 2.5\n", 2, "non-negative integer"),
    ("2D-Map\nCairn: RobotHome 0 zero 0 \"\" ICON \"h\"\n", 2, "bad number 'zero'"),
    ("2D-Map\nCairn: RobotHome 0 0\n", 2, "Cairn"),
    ("2D-Map\nCairn: Goal 0 0 0 \"unterminated ICON\n", 2, "Cairn"),
    ("2D-Map\nCairn: BoxObstacle 0 0 0 \"\" ICON \"b\" 1 2\n", 2, "corners"),
    ("2D-Map\njust words\n", 2, "Key: values"),
    ("3D-Map\n", 1, "2D-Map"),
    ("", 1, "2D-Map"),
])
def test_malformed_maps_name_file_and_line(tmp_path: Path, text: str, line: int,
                                           what: str) -> None:
    path = tmp_path / "broken.map"
    path.write_text(text)
    with pytest.raises(MapFormatError) as info:
        load_map(path)
    message = str(info.value)
    assert str(path) in message
    assert f":{line}:" in message
    assert what in message
    assert info.value.line_no == line
    assert isinstance(info.value, ValueError)


def test_dump_then_load_round_trip() -> None:
    world = World("rt", np.array([[0, 0, 5000, 0], [0, 2000, 5000, 2000]], float),
                  np.concatenate([box_segments(1000, 500, 400, 600),
                                  box_segments(3000, 1200, 500, 500, math.pi / 2)]),
                  (100.0, 200.0, math.radians(45)), (4000.0, 1000.0))
    text = dump_map(world)
    assert text.startswith("2D-Map\n")
    assert "MapInfo: SectorType Name=BoxObstacle" in text
    back = parse_map(text, "rt.map", "rt")
    np.testing.assert_array_equal(back.walls, world.walls)
    assert back.start == pytest.approx(world.start)
    assert back.goal == world.goal
    # Same boxes as point sets (rotation by 90 deg swaps the edge order, not the shape).
    for k in range(2):
        got = np.unique(np.round(back.obstacles[4 * k:4 * k + 4, :2]), axis=0)
        want = np.unique(np.round(world.obstacles[4 * k:4 * k + 4, :2]), axis=0)
        np.testing.assert_array_equal(got, want)
