"""Sonar geometry, firing schedule, POLLING and the new-readings buffer."""

import math

import numpy as np
import pytest

from p2dx_maps.world import World
from sim_device.sonar import SonarArray

# ARIA p2dx.p sonar poses (ARCOS.md 6.2): x mm forward, y mm left, heading deg CCW.
P2DX_SONAR = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
              (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
              (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
              (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90)]

FRONT_WALL = World("front", np.array([[1000.0, -3000.0, 1000.0, 3000.0]]), np.zeros((0, 4)))
EMPTY = World("empty", np.zeros((0, 4)), np.zeros((0, 4)))


def expected_front_wall(disc: int, half_angle: float = 15.0) -> float:
    """Nearest range of the cone to the wall x = 1000 for a robot at the origin facing +x."""
    x, _, th = P2DX_SONAR[disc]
    nearest = min(abs(a) for a in (th - half_angle, th + half_angle, 0.0)
                  if th - half_angle <= a <= th + half_angle)
    return (1000.0 - x) / math.cos(math.radians(nearest))


def test_forward_discs_see_the_wall_at_expected_ranges() -> None:
    sonar = SonarArray(P2DX_SONAR)
    ranges = sonar.measure([2, 3, 4, 5], (0.0, 0.0, 0.0), FRONT_WALL)
    for disc, got in zip([2, 3, 4, 5], ranges, strict=False):
        assert abs(got - expected_front_wall(disc)) < 20.0, disc
    assert abs(ranges[1] - 834.0) < 20.0 and abs(ranges[2] - 834.0) < 20.0


def test_open_space_reads_max_range_and_rear_sees_nothing() -> None:
    sonar = SonarArray(P2DX_SONAR)
    ranges = sonar.measure([0, 7, 8, 11, 12], (0.0, 0.0, 0.0), FRONT_WALL)
    assert ranges == [5000.0] * 5


def test_pose_is_applied_rotated_robot() -> None:
    sonar = SonarArray(P2DX_SONAR)
    # Robot at (0, -500) facing +y; wall x = 1000 is now on its right: disc 7 (heading -90).
    got = sonar.measure([7], (0.0, -500.0, math.pi / 2), FRONT_WALL)[0]
    assert abs(got - (1000.0 - 136.0)) < 20.0


def test_min_range_clamp_and_noise_is_seeded() -> None:
    near = World("near", np.array([[200.0, -3000.0, 200.0, 3000.0]]), np.zeros((0, 4)))
    sonar = SonarArray(P2DX_SONAR, min_range_mm=100.0)
    assert sonar.measure([3], (0.0, 0.0, 0.0), near) == [100.0]
    a = SonarArray(P2DX_SONAR, noise_std_mm=10.0, rng=np.random.default_rng(5))
    b = SonarArray(P2DX_SONAR, noise_std_mm=10.0, rng=np.random.default_rng(5))
    ra = a.measure([3, 4], (0.0, 0.0, 0.0), FRONT_WALL)
    assert ra == b.measure([3, 4], (0.0, 0.0, 0.0), FRONT_WALL)
    assert ra != SonarArray(P2DX_SONAR).measure([3, 4], (0.0, 0.0, 0.0), FRONT_WALL)


def test_specular_rays_are_lost_at_grazing_incidence() -> None:
    # Disc 1 (heading 50 deg) hits the wall at 35..65 deg incidence; limit 30 deg, p = 1.
    sonar = SonarArray(P2DX_SONAR, specular_miss_prob=1.0, specular_angle_deg=30.0)
    assert sonar.measure([1], (0.0, 0.0, 0.0), FRONT_WALL) == [5000.0]
    assert sonar.measure([3], (0.0, 0.0, 0.0), FRONT_WALL)[0] < 900.0


def test_firing_order_simultaneous_arrays() -> None:
    sonar = SonarArray(P2DX_SONAR)
    first = sonar.advance(0.1, (0.0, 0.0, 0.0), EMPTY)
    assert [d for d, _ in first] == [0, 8, 1, 9, 2, 10]
    assert [d for d, _ in sonar.take_new()] == [0, 8, 1, 9, 2, 10]
    sonar.advance(0.2, (0.0, 0.0, 0.0), EMPTY)
    assert [d for d, _ in sonar.take_new()] == [3, 11, 4, 12]
    assert sonar.take_new() == []


def test_staggered_arrays_give_exactly_five_per_100ms() -> None:
    sonar = SonarArray(P2DX_SONAR, stagger_s=0.02)
    counts = []
    for k in range(1, 9):
        sonar.advance(0.1 * k, (0.0, 0.0, 0.0), EMPTY)
        new = sonar.take_new()
        discs = [d for d, _ in new]
        assert len(set(discs)) == len(discs)
        counts.append(len(new))
    assert counts == [5] * 8
    assert all(r == 5000.0 for _, r in new)


def test_take_new_keeps_latest_reading_per_disc() -> None:
    sonar = SonarArray(P2DX_SONAR)
    sonar.set_sequence(bytes([4]))                     # disc 3 only, fires every 40 ms
    sonar.advance(0.05, (0.0, 0.0, 0.0), FRONT_WALL)   # t = 0, 0.04
    sonar.advance(0.1, (-500.0, 0.0, 0.0), FRONT_WALL)  # t = 0.08, robot moved back
    new = sonar.take_new()
    assert len(new) == 1 and new[0][0] == 3
    assert abs(new[0][1] - (1334.0 / math.cos(math.radians(2.5)))) < 1.0


def test_readings_nobody_takes_stay_bounded_and_the_latest_per_disc() -> None:
    untaken, taken = SonarArray(P2DX_SONAR), SonarArray(P2DX_SONAR)
    latest: dict[int, float] = {}  # what every take of ``taken`` says, folded per disc
    for k in range(1, 201):  # 20 s of firings, the robot backing off the wall
        pose = (-5.0 * k, 0.0, 0.0)
        untaken.advance(0.1 * k, pose, FRONT_WALL)
        taken.advance(0.1 * k, pose, FRONT_WALL)
        for disc, rng_mm in taken.take_new():
            latest.pop(disc, None)
            latest[disc] = rng_mm
    assert len(untaken._pending) <= 4 * untaken.n_discs  # folded as it went, not 500 readings
    assert untaken.take_new() == list(latest.items())


def test_polling_sequence_and_silence() -> None:
    sonar = SonarArray(P2DX_SONAR)
    sonar.set_sequence(bytes([4, 5, 12]))              # 1-based: discs 3, 4 front; 11 rear
    assert sonar.sequence == [[3, 4], [11]]
    sonar.advance(0.1, (0.0, 0.0, 0.0), EMPTY)
    # t=0: 3, 11; t=0.04: 4, 11; t=0.08: 3, 11 -> latest per disc, oldest first
    assert [d for d, _ in sonar.take_new()] == [4, 3, 11]
    sonar.set_sequence(b"")
    assert sonar.advance(1.0, (0.0, 0.0, 0.0), EMPTY) == []


def test_disabled_fires_nothing_and_resumes() -> None:
    sonar = SonarArray(P2DX_SONAR)
    sonar.enabled = False
    assert sonar.advance(0.5, (0.0, 0.0, 0.0), EMPTY) == []
    assert sonar.take_new() == []
    sonar.enabled = True
    assert [d for d, _ in sonar.advance(0.55, (0.0, 0.0, 0.0), EMPTY)] == [0, 8]


def test_bad_sequence_rejected() -> None:
    with pytest.raises(ValueError, match="disc 16"):
        SonarArray(P2DX_SONAR, sequence=[[16]])


def test_sequence_1based_reports_the_polling_order() -> None:
    sonar = SonarArray(P2DX_SONAR)
    assert sonar.sequence_1based == bytes([1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15, 8, 16])
    sonar.set_sequence(b"\x01\x04")
    assert sonar.sequence_1based == b"\x01\x04"
    assert sonar.sequence == [[0, 3], []]


@pytest.mark.parametrize("world_name", ["office", "random_office_3"])
def test_an_ideal_firing_in_c_reads_what_the_ray_by_ray_loop_reads(
        world_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """World.sonar_ranges (all rays of a firing in one C call) against measure's own loop
    (cast_ray ray by ray), bit for bit, over random poses and disc sets."""
    from p2dx_maps.world_gen import random_office
    from p2dx_maps.worlds import load_world

    world = random_office(3) if world_name.startswith("random") else load_world("office")
    sonar = SonarArray(P2DX_SONAR, model="single", min_range_mm=150.0)  # the emulator's default
    rng = np.random.default_rng(11)
    lo, hi = world.segments[:, [0, 1]].min(axis=0), world.segments[:, [0, 1]].max(axis=0)
    cases = []
    for _ in range(400):
        pose = (float(rng.uniform(lo[0], hi[0])), float(rng.uniform(lo[1], hi[1])),
                float(rng.uniform(-math.pi, math.pi)))
        discs = rng.permutation(16)[: int(rng.integers(1, 17))].tolist()
        cases.append((discs, pose))
    calls = 0
    c_ranges = World.sonar_ranges

    def counted(*args: object) -> list[float] | None:
        nonlocal calls
        calls += 1
        return c_ranges(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(World, "sonar_ranges", counted)
    in_c = [sonar.measure(d, p, world) for d, p in cases]
    assert calls == len(cases)  # every firing went through the one C call
    assert all(isinstance(r, float) for rs in in_c for r in rs)
    monkeypatch.setattr(World, "sonar_ranges", lambda *args: None)  # the loop, ray by ray
    by_ray = [sonar.measure(d, p, world) for d, p in cases]
    assert np.array(sum(in_c, [])).tobytes() == np.array(sum(by_ray, [])).tobytes()
    values = np.array(sum(in_c, []))
    assert (values == 5000.0).any() and (values == 150.0).any()  # misses and near hits
    assert ((values > 150.0) & (values < 5000.0)).mean() > 0.3
