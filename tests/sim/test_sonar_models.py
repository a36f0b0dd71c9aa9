"""The two sonar projection models (Stage's names): ``single`` casts one ray along each
transducer axis (AMRISim's Pioneer sonar, our default); ``closest`` takes the nearest hit of
a 30 deg cone and may drop readings whose cone hits spread widely (AMRISim's throwaway)."""

import math

import numpy as np
import pytest

from fusion_runtime.cli.errors import UsageError
from fusion_runtime.cli.main import build_parser
from fusion_runtime.cli.sim import emulator_settings
from p2dx_maps.world import World, box_segments
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.sonar import SonarArray

# ARIA p2dx.p sonar poses (ARCOS.md 6.2): x mm forward, y mm left, heading deg CCW.
P2DX_SONAR = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
              (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
              (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
              (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90)]
FRONT_WALL = World("front", np.array([[1000.0, -3000.0, 1000.0, 3000.0]]), np.zeros((0, 4)))
ORIGIN = (0.0, 0.0, 0.0)


def _axis_range_to_front_wall(disc: int) -> float:
    """Distance (mm) along disc's axis from its transducer to the wall x = 1000."""
    x, _, th = P2DX_SONAR[disc]
    return (1000.0 - x) / math.cos(math.radians(th))


def test_single_reads_along_the_axis() -> None:
    sonar = SonarArray(P2DX_SONAR, model="single")
    got = sonar.measure([2, 3, 4, 5], ORIGIN, FRONT_WALL)
    for disc, rng in zip([2, 3, 4, 5], got, strict=True):
        assert rng == pytest.approx(_axis_range_to_front_wall(disc), abs=0.01), disc
    # The 30 deg disc: 852 / cos 30 = 983.8 mm on its axis; the cone's nearest ray (at 15 deg)
    # is 852 / cos 15 = 882.1 mm.
    assert got[0] == pytest.approx(983.8, abs=0.1)
    cone = SonarArray(P2DX_SONAR, model="closest").measure([2], ORIGIN, FRONT_WALL)[0]
    assert cone == pytest.approx(882.1, abs=0.1)


def test_single_misses_what_is_off_axis_and_closest_sees_it() -> None:
    # A post 15 deg left of disc 3's axis (heading 10 deg from (166, 27)): at the cone edge.
    a = math.radians(25.0)
    cx, cy = 166 + 1500 * math.cos(a), 27 + 1500 * math.sin(a)
    post = World("post", np.zeros((0, 4)), box_segments(cx, cy, 100, 100))
    assert SonarArray(P2DX_SONAR, model="single").measure([3], ORIGIN, post) == [5000.0]
    assert SonarArray(P2DX_SONAR, model="closest").measure([3], ORIGIN, post)[0] < 1500.0


def test_single_range_limits_are_100_to_5000_mm() -> None:
    near = World("near", np.array([[200.0, -3000.0, 200.0, 3000.0]]), np.zeros((0, 4)))
    far = World("far", np.array([[5300.0, -3000.0, 5300.0, 3000.0]]), np.zeros((0, 4)))
    sonar = SonarArray(P2DX_SONAR, model="single", min_range_mm=100.0, max_range_mm=5000.0)
    assert sonar.measure([3], ORIGIN, near) == [100.0]
    assert sonar.measure([3], ORIGIN, far) == [5000.0]


def _edge_world() -> World:
    """A box that fills the right half of disc 3's cone at 600 mm, the far wall at 3000."""
    wall = np.array([[3000.0, -3000.0, 3000.0, 3000.0]])
    return World("edge", wall, box_segments(800, -60, 200, 300))


def test_throwaway_drops_wide_spread_cones_only() -> None:
    world = _edge_world()
    keep = SonarArray(P2DX_SONAR, model="closest").measure([3], ORIGIN, world)[0]
    assert keep < 700.0
    drop = SonarArray(P2DX_SONAR, model="closest", throwaway_prob=1.0)
    assert drop.measure([3], ORIGIN, world) == [5000.0]
    # A flat wall seen head-on: the cone hits spread by < 400 mm, nothing is thrown away.
    assert drop.measure([3, 4], ORIGIN, FRONT_WALL)[0] < 900.0
    # single has no cone, so no throwaway.
    single = SonarArray(P2DX_SONAR, model="single", throwaway_prob=1.0)
    assert single.measure([3], ORIGIN, FRONT_WALL)[0] < 900.0


def test_throwaway_is_seeded() -> None:
    world = _edge_world()

    def draws(seed: int) -> list[float]:
        sonar = SonarArray(P2DX_SONAR, model="closest", throwaway_prob=0.5,
                           rng=np.random.default_rng(seed))
        return [sonar.measure([3], ORIGIN, world)[0] for _ in range(40)]

    first = draws(3)
    assert first == draws(3)
    assert 5000.0 in first and min(first) < 700.0
    assert first != draws(4)


def test_bad_model_and_probability_rejected() -> None:
    with pytest.raises(ValueError, match="single, closest"):
        SonarArray(P2DX_SONAR, model="cone")
    with pytest.raises(ValueError, match="throwaway_prob"):
        SonarArray(P2DX_SONAR, model="closest", throwaway_prob=1.5)


def test_emulator_default_is_single_and_closest_is_the_cone() -> None:
    pose = (0.0, 0.0, 30.0)  # office corridor, facing 30 deg: disc 2 looks at 60 deg
    single = Emulator(EmulatorSettings(world="office", pose=pose))
    closest = Emulator(EmulatorSettings(world="office", pose=pose, sonar_model="closest"))
    assert single.sonar.model == "single" and closest.sonar.model == "closest"
    a = single.sonar.measure(range(16), single.robot.true_pose, single.world)
    b = closest.sonar.measure(range(16), closest.robot.true_pose, closest.world)
    assert all(rc <= rs + 1e-9 for rs, rc in zip(a, b, strict=True))  # a cone never reads longer
    assert sum(rc < rs - 50 for rs, rc in zip(a, b, strict=True)) >= 3


def _sim_args(*argv: str):  # type: ignore[no-untyped-def]
    return build_parser().parse_args(["sim", *argv])


def test_cli_sonar_model_option() -> None:
    assert emulator_settings(_sim_args()).sonar_model == "single"
    s = emulator_settings(_sim_args("--sonar-model", "closest", "--sonar-throwaway", "0.8"))
    assert s.sonar_model == "closest" and s.sonar_throwaway_prob == 0.8
    with pytest.raises(SystemExit):
        _sim_args("--sonar-model", "cone")
    with pytest.raises(UsageError, match="needs --sonar-model closest"):
        emulator_settings(_sim_args("--sonar-throwaway", "0.5"))
    with pytest.raises(UsageError, match="0..1"):
        emulator_settings(_sim_args("--sonar-model", "closest", "--sonar-throwaway", "2"))


def test_demo_accepts_the_sonar_options() -> None:
    args = build_parser().parse_args(["demo", "--sonar-model", "closest", "--sonar-noise", "20"])
    assert args.sonar_model == "closest" and args.sonar_noise == 20.0
