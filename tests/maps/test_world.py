"""World geometry: ray casting, clearance, footprint collisions; built-in world registry."""

import math

import numpy as np
import pytest

from p2dx_maps.route import ideal_route
from p2dx_maps.world import World
from p2dx_maps.worlds import WORLDS, UnknownWorldError, list_worlds, load_world

SQUARE = World("sq", np.array([[-1000, -1000, 1000, -1000], [1000, -1000, 1000, 1000],
                               [1000, 1000, -1000, 1000], [-1000, 1000, -1000, -1000]], float),
               np.zeros((0, 4)))


def test_raycast_distances_and_misses() -> None:
    o = np.zeros((4, 2))
    d = SQUARE.raycast(o, np.array([0.0, math.pi / 2, math.pi / 4, math.pi]), 5000.0)
    np.testing.assert_allclose(d, [1000.0, 1000.0, 1000.0 * math.sqrt(2), 1000.0])
    short = SQUARE.raycast(o[:1], np.array([0.0]), 999.0)
    assert short[0] == math.inf
    outside = SQUARE.raycast(np.array([[3000.0, 0.0]]), np.array([0.0]), 5000.0)
    assert outside[0] == math.inf


def test_raycast_incidence_cosine() -> None:
    _, cos_inc = SQUARE.raycast_hits(np.zeros((2, 2)), np.array([0.0, math.radians(30)]), 5e3)
    np.testing.assert_allclose(cos_inc, [1.0, math.cos(math.radians(30))])


def test_clearance_and_circle() -> None:
    c = SQUARE.clearance(np.array([[0.0, 0.0], [900.0, 0.0], [2000.0, 2000.0]]))
    np.testing.assert_allclose(c, [1000.0, 100.0, 1000.0 * math.sqrt(2)])
    assert SQUARE.collides_circle(800.0, 0.0, 250.0)
    assert not SQUARE.collides_circle(700.0, 0.0, 250.0)


def test_collides_box_front_rear_and_rotation() -> None:
    # Box: front 210, rear 301, half width 212.5.
    assert not SQUARE.collides_box(780.0, 0.0, 0.0, 210.0, 301.0, 212.5)
    assert SQUARE.collides_box(795.0, 0.0, 0.0, 210.0, 301.0, 212.5)
    assert SQUARE.collides_box(-700.0, 0.0, 0.0, 210.0, 301.0, 212.5)   # rear 301
    assert not SQUARE.collides_box(780.0, 0.0, math.pi / 2, 210.0, 301.0, 212.5)
    # A segment entirely inside the box counts.
    tiny = World("t", np.array([[0.0, 0.0, 10.0, 0.0]]), np.zeros((0, 4)))
    assert tiny.collides_box(0.0, 0.0, 0.3, 210.0, 301.0, 212.5)


def test_box_clearance_facing_rotated_and_touching() -> None:
    # front 210, rear 301, half width 212.5 at the centre of a 2 m square
    assert SQUARE.box_clearance(0.0, 0.0, 0.0, 210.0, 301.0, 212.5) == pytest.approx(699.0)
    # 500 mm forward: the front face is 290 mm from the east wall
    assert SQUARE.box_clearance(500.0, 0.0, 0.0, 210.0, 301.0, 212.5) == pytest.approx(290.0)
    # turned 90°: the side (212.5) faces north and south, 787.5 mm from both walls
    assert SQUARE.box_clearance(0.0, 0.0, math.pi / 2, 210.0, 301.0, 212.5) == pytest.approx(699.0)
    assert SQUARE.box_clearance(0.0, 500.0, math.pi / 2, 210.0, 301.0, 212.5) == pytest.approx(290.0)
    # 45° in a corner: the nearest point is a body corner, not a face
    th = math.radians(45)
    cx, cy = 500.0, 500.0
    corner = (cx + math.cos(th) * 210.0 - math.sin(th) * 212.5,
              cy + math.sin(th) * 210.0 + math.cos(th) * 212.5)
    expected = min(1000.0 - corner[1], 1000.0 - (cx + math.cos(th) * 210.0 + math.sin(th) * 212.5))
    assert SQUARE.box_clearance(cx, cy, th, 210.0, 301.0, 212.5) == pytest.approx(expected)
    assert SQUARE.box_clearance(800.0, 0.0, 0.0, 210.0, 301.0, 212.5) == 0.0
    # a segment's endpoint nearer than any corner: a short wall stub in front of the face
    stub = World("s", np.array([[600.0, -50.0, 600.0, 50.0]]), np.zeros((0, 4)))
    assert stub.box_clearance(0.0, 0.0, 0.0, 210.0, 301.0, 212.5) == pytest.approx(390.0)
    assert stub.box_clearance(0.0, 0.0, 0.0, 210.0, 301.0, 212.5, radius=100.0) == math.inf


def test_registry_lists_and_loads_every_world() -> None:
    names = [n for n, _ in list_worlds()]
    assert names == list(WORLDS) == ["office", "open_room", "corridor", "cluttered", "wall"]
    for name in names:
        world = load_world(name)
        assert world.name == name and world.goal is not None and len(world.walls) > 0
    assert len(load_world("cluttered").obstacles) == 24


def test_load_world_by_path_and_unknown_name() -> None:
    world = load_world(str(WORLDS["corridor"]))
    assert world.name == "corridor"
    with pytest.raises(UnknownWorldError, match="office") as info:
        load_world("moon_base")
    assert "moon_base" in str(info.value)
    with pytest.raises(UnknownWorldError, match="not found"):
        load_world("/nonexistent/dir/x.map")


def test_office_layout() -> None:
    office = load_world("office")
    assert office.start == (0.0, 0.0, 0.0) and office.goal == (12000.0, 5000.0)
    # Side walls of both corridors are 2 m apart where present.
    walls = office.with_obstacles(False)
    assert walls.clearance(np.array([[500.0, 0.0]]))[0] == pytest.approx(1000.0)
    assert walls.clearance(np.array([[12000.0, 2000.0]]))[0] == pytest.approx(1000.0)
    # Two 0.4 m boxes in the way.
    boxes = office.obstacles.reshape(2, 4, 4)
    sizes = [np.ptp(b[:, [0, 2]]) for b in boxes]
    assert sizes == pytest.approx([400.0, 400.0])
    solid = office.with_obstacles(True)
    # Each box leaves a robot on the centre line less than 200 mm of body clearance ...
    on_line = np.array([[3200.0, 0.0], [10000.0, 0.0]])
    np.testing.assert_allclose(solid.clearance(on_line), [400.0, 400.0], atol=1e-6)
    # ... while each pass is wide enough for 400 mm of sonar safety on both sides.
    passes = np.array([[3200.0, -300.0], [10000.0, 300.0]])
    np.testing.assert_allclose(solid.clearance(passes), 700.0)
    route = ideal_route(office, (0.0, 0.0), (12000.0, 5000.0), 250.0, include_obstacles=True)
    assert route.min_clearance_mm > 250.0


def test_office_has_doors_and_one_sided_stretch() -> None:
    office = load_world("office")
    up = office.raycast(np.array([[x, 0.0] for x in (1950.0, 7500.0, 4000.0)]),
                        np.full(3, math.pi / 2), 10000.0)
    assert up[0] == pytest.approx(4000.0)          # door into room A
    assert up[1] == pytest.approx(5000.0)          # open stretch into the hall
    assert up[2] == pytest.approx(1000.0)          # plain wall
    down = office.raycast(np.array([[5450.0, 0.0]]), np.array([-math.pi / 2]), 10000.0)
    assert down[0] == pytest.approx(4000.0)        # door into room B
