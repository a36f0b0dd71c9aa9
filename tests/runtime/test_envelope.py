"""The map envelope: a fused command's way to a stop checked against the map, by hand in the
2 m corridor (walls at y = -1000 and +1000 mm), and on map missions against the emulator's
truth (batch link, two_rooms.map)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fusion_runtime.envelope import Dynamics, MapEnvelope, arc_pose, brake_path
from fusion_runtime.recovery import Body
from p2dx_benchmarks.map_missions import run_map_mission
from p2dx_maps.worlds import load_world

TWO_ROOMS = Path(__file__).resolve().parents[1] / "maps" / "data" / "two_rooms.map"
# the Pioneer's rectangle about its axle: 210 mm ahead, 301 mm behind, 212.5 mm each side
PIONEER = Body(210.0, 301.0, 212.5)


@pytest.fixture(scope="module")
def envelope() -> MapEnvelope:
    return MapEnvelope(load_world("corridor"), margin_mm=100.0)


def test_a_stop_from_full_speed_covers_what_the_decelerations_say() -> None:
    # 300 mm/s kept for 0.8 s (240 mm), then 300 mm/s at 300 mm/s^2: 1 s and 150 mm more
    poses = brake_path(0.0, 0.0, 0.0, (300.0, 0.0), (300.0, 0.0), Dynamics(), 0.8, 0.1)
    assert poses[-1][0] == pytest.approx(240.0 + 150.0, abs=16.0)  # 0.1 s Euler steps
    assert len(poses) == pytest.approx(18, abs=1)
    assert all(p[1] == 0.0 and p[2] == 0.0 for p in poses)
    # from a standstill the speed ramps up first: 0.8 s at 300 mm/s^2 reaches 240 mm/s after
    # 96 mm, and the stop from there takes 96 mm more
    ramp = brake_path(0.0, 0.0, 0.0, (0.0, 0.0), (300.0, 0.0), Dynamics(), 0.8, 0.1)
    assert ramp[-1][0] == pytest.approx(96.0 + 96.0, abs=16.0)


def test_an_arc_ends_where_the_circle_says() -> None:
    # a quarter circle of radius 1000 mm at 500 mm/s takes pi s
    x, y, th = arc_pose(0.0, 0.0, 0.0, 500.0, 0.5, math.pi)
    assert (x, y, th) == pytest.approx((1000.0, 1000.0, math.pi / 2.0))


def test_a_command_that_nothing_can_reach_goes_out_as_it_is(envelope: MapEnvelope) -> None:
    # mid-corridor, heading down it: 787 mm each side, far more than any stop can use
    assert envelope.limit(2000.0, 0.0, 0.0, 300.0, 30.0, PIONEER, (300.0, 0.0)) == (
        300.0, 30.0, None)


def test_a_turn_toward_the_wall_is_eased_until_its_way_keeps_the_margin(
        envelope: MapEnvelope) -> None:
    # 420 mm from the axle to the right wall, the nose 20 deg toward it: the front corner
    # is 210 sin 20 + 212.5 cos 20 = 271.5 mm out, which leaves 148.5 mm; a hard right turn at
    # 300 mm/s would bring the body to the wall
    world = envelope.solids
    x, y, th = 2000.0, -580.0, math.radians(-20.0)
    now = world.box_clearance(x, y, th, 210.0, 301.0, 212.5)
    assert now == pytest.approx(148.5, abs=0.5)
    fused = (300.0, -60.0)
    path = brake_path(x, y, th, (300.0, 0.0), fused, Dynamics(), 0.8, 0.1)
    assert min(world.box_clearance(*p, 210.0, 301.0, 212.5) for p in path) < 50.0
    v, w, note = envelope.limit(x, y, th, *fused, PIONEER, (300.0, 0.0))
    assert note is not None and note.startswith("envelope:")
    assert (v, w) != fused
    path = brake_path(x, y, th, (300.0, 0.0), (v, w), Dynamics(), 0.8, 0.1)
    assert min(world.box_clearance(*p, 210.0, 301.0, 212.5) for p in path) >= 100.0


def test_a_body_already_inside_the_margin_may_not_come_nearer(envelope: MapEnvelope) -> None:
    # 60 mm from the wall, parallel to it: straight on keeps 60 mm, a drift toward it does not
    x, y = 2000.0, -1000.0 + 212.5 + 60.0
    assert envelope.limit(x, y, 0.0, 200.0, 0.0, PIONEER, (200.0, 0.0))[2] is None
    v, w, note = envelope.limit(x, y, 0.0, 200.0, -30.0, PIONEER, (200.0, 0.0))
    assert note is not None and w > -30.0
    path = brake_path(x, y, 0.0, (200.0, 0.0), (v, w), Dynamics(), 0.8, 0.1)
    world = envelope.solids
    assert min(world.box_clearance(*p, 210.0, 301.0, 212.5) for p in path) >= 60.0 - 0.5


def test_a_turn_on_the_spot_whose_rear_would_swing_into_the_wall_is_refused(
        envelope: MapEnvelope) -> None:
    # 330 mm from the wall, facing down the corridor: the rear corners reach 368 mm turning
    x, y = 2000.0, -1000.0 + 330.0
    assert not envelope.turn_keeps(x, y, 0.0, math.radians(90.0), PIONEER)
    assert envelope.turn_keeps(2000.0, 0.0, 0.0, math.radians(180.0), PIONEER)


def test_a_standstill_the_envelope_keeps_up_is_released(envelope: MapEnvelope) -> None:
    # facing the end wall 300 mm away at a crawl: every way on comes nearer, so it stops...
    env = MapEnvelope(envelope.solids, margin_mm=100.0)
    x, y, th = 19000.0 - 210.0 - 90.0, 0.0, 0.0
    first = env.limit(x, y, th, 100.0, 0.0, PIONEER, (0.0, 0.0), t_s=10.0)
    assert abs(first[0]) < 30.0 and first[2] is not None
    # ...and after a second of that, for two seconds, only a way within 20 mm of the wall is
    # refused: at 60 mm/s the way to a stop covers 48 mm and ends 42 mm short of it
    v, w, note = env.limit(x, y, th, 100.0, 0.0, PIONEER, (0.0, 0.0), t_s=11.0)
    assert 30.0 <= v < 100.0 and w == 0.0 and note is not None and note.endswith("(released)")
    # 15 mm short, every way on comes within 20 mm (a turn swings a front corner forward):
    # a stop, never the fused command as it is
    touching = (19000.0 - 210.0 - 15.0, 0.0, 0.0)
    assert env.limit(*touching, 100.0, 0.0, PIONEER, (0.0, 0.0), t_s=12.5) == (
        0.0, 0.0, "envelope: stop (released)")
    # then the margin is back
    assert env.limit(x, y, th, 100.0, 0.0, PIONEER, (0.0, 0.0), t_s=13.5)[0] < 30.0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="margin_mm"):
        MapEnvelope(load_world("corridor"), margin_mm=0.0)


def test_on_map_missions_the_true_body_keeps_more_room() -> None:
    # two goals x six seeds, by the emulator's truth (the least distance from the body's
    # rectangle to a wall over each run); without the envelope and the side guard 6 of 12
    # runs come within 100 mm, the nearest 10 mm; the side guard alone keeps the nearest
    # beyond 20 mm, from the echoes
    least = {}
    cases = {"neither": {"route.envelope_margin_mm": 0, "loop.side_guard": False},
             "side guard": {"route.envelope_margin_mm": 0},
             "envelope": {"route.envelope_margin_mm": 100, "loop.side_guard": False}}
    for name, settings in cases.items():
        runs = [run_map_mission(TWO_ROOMS, goal, seed, settings)
                for goal in ("window", "desk") for seed in range(6)]
        assert all(r.outcome == "goal" and r.collisions == 0 for r in runs)
        least[name] = sorted(r.clearance_min_mm for r in runs)
    assert least["neither"][0] < 20.0 < least["side guard"][0]
    assert least["envelope"][0] > least["neither"][0] + 30.0
    assert sum(c < 100.0 for c in least["envelope"]) < sum(c < 100.0 for c in least["neither"])


def test_the_margin_is_what_the_route_keeps_where_that_is_less(envelope: MapEnvelope) -> None:
    # no route: the configured margin everywhere
    assert envelope.margin_at(2000.0, 700.0, PIONEER) == 100.0
    # a route 700 mm up the corridor: the body on it keeps 1000 - 700 - 212.5 = 87.5 mm, so
    # within 600 mm of it the margin is that less 15 mm; away from it, the margin as set
    route = ((0.0, 700.0), (6000.0, 700.0))
    envelope.follow(route)
    try:
        assert envelope.margin_at(2000.0, 600.0, PIONEER) == pytest.approx(72.5, abs=0.5)
        assert envelope.margin_at(2000.0, -500.0, PIONEER) == 100.0
        # a route along the wall: never below the floor of 60 mm
        envelope.follow(((0.0, 780.0), (6000.0, 780.0)))
        assert envelope.margin_at(2000.0, 780.0, PIONEER) == 60.0
        # the middle of the corridor keeps 787.5 mm: the margin as set
        envelope.follow(((0.0, 0.0), (6000.0, 0.0)))
        assert envelope.margin_at(2000.0, 0.0, PIONEER) == 100.0
    finally:
        envelope.follow(None)
