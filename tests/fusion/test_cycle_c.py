"""The control cycle in C (fusion_runtime/fusion/_cycle.c) against the Python blocks it
mirrors: the same records, field by field and bit for bit, over random and recorded inputs
and every configuration branch (fusion methods, DIF memory, inverse dynamics, both abrupt
modes, protected controllers), across new legs and resets. The C reproduces CPython 3.11's
math.hypot: on another Python the C cycle is not used and these comparisons are skipped."""

from __future__ import annotations

import math
import random
import struct
import sys
from collections.abc import Iterator
from dataclasses import fields
from typing import Any

import numpy as np
import pytest

from fusion_runtime.config import Config
from fusion_runtime.fusion import core as core_module

# the install builds the extension (make install); without it these tests fail, as those of
# the other C twins do, rather than pass by skipping
from fusion_runtime.fusion._cycle import hypot as c_hypot
from fusion_runtime.fusion.controllers import ControllerCommand
from fusion_runtime.fusion.core import FusionCore, fusion_engine
from fusion_runtime.fusion.settings import (
    DifConfig,
    FusionConfig,
    InverseDynamicsConfig,
    SupervisorConfig,
)
from fusion_runtime.records import CycleRecord
from p2dx_bridge.params import params_for
from p2dx_records.accel import built, pure_python
from tests.support.sonar_geometry import P2DX, ray_ranges

pytestmark = pytest.mark.skipif(sys.version_info[:2] != (3, 11),
                                reason="the C cycle reproduces CPython 3.11's math.hypot")

BREAKPOINTS = (500.0, 900.0, 1500.0, 2500.0, 4000.0)


def bits(value: Any) -> Any:
    """A value with its floats as their bit patterns (nan == nan, -0.0 != 0.0), recursively."""
    if isinstance(value, float):
        return ("f", struct.pack("<d", value))
    if isinstance(value, tuple):
        return tuple(bits(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return (type(value).__name__,) + tuple(bits(getattr(value, f.name)) for f in fields(value))
    return (type(value).__name__, value)


def random_range(rng: random.Random) -> float:
    """A sonar range (mm) with the cases the cycle branches on: no echo, not fresh, beyond
    the range limit, at and around the fuzzy breakpoints, very near."""
    pick = rng.random()
    if pick < 0.1:
        return math.inf
    if pick < 0.2:
        return math.nan
    if pick < 0.25:
        return 5000.0 + rng.uniform(0.0, 2000.0)
    if pick < 0.35:
        return rng.choice(BREAKPOINTS) + rng.choice((0.0, -1e-9, 1e-9, rng.uniform(-30, 30)))
    if pick < 0.4:
        return rng.uniform(0.0, 50.0)
    return rng.uniform(100.0, 5000.0)


def corridor_scene(rng: random.Random, x: float, y: float, th: float) -> list[float]:
    """Exact ranges (mm) in a corridor along the x axis, of random width, with a wall
    segment across part of the way ahead now and then; a few readings lost or noisy."""
    half = rng.uniform(500.0, 1500.0)
    segs = [(-1e5, half, 1e5, half), (-1e5, -half, 1e5, -half)]
    if rng.random() < 0.5:
        ox, oy = x + rng.uniform(300.0, 2500.0), rng.uniform(-half, half)
        segs.append((ox, oy - rng.uniform(100.0, 600.0), ox, oy + rng.uniform(100.0, 600.0)))
    ranges = ray_ranges(x, y, th, segs).tolist()
    for i in range(len(ranges)):
        if rng.random() < 0.05:
            ranges[i] = math.nan
        elif rng.random() < 0.2:
            ranges[i] = max(0.0, ranges[i] + rng.uniform(-20.0, 20.0))
    return ranges


def random_inputs(rng: random.Random, n: int, n_discs: int = 16) -> Iterator[tuple[Any, ...]]:
    """``n`` cycles in stretches: a robot driving down a corridor toward a goal ahead (all
    four controllers come into context), or moving among random echoes, where every range
    case turns up; now and then a new goal, or the goal right under the robot."""
    x = rng.uniform(-5000, 5000)
    y = rng.uniform(-400, 400)
    th = rng.uniform(-0.5, 0.5)
    ranges = [random_range(rng) for _ in range(n_discs)]
    goal = (x + rng.uniform(1000, 9000), rng.uniform(-600, 600))
    scene = n_discs == 16
    for k in range(n):
        if k % 50 == 0:
            scene = n_discs == 16 and rng.random() < 0.6
        x += rng.uniform(0, 40) if scene else rng.uniform(-40, 40)
        y = max(-400.0, min(400.0, y + rng.uniform(-30, 30)))
        th += rng.uniform(-0.2, 0.2) * (10.0 if rng.random() < 0.02 else 1.0)
        if scene:
            th = max(-0.7, min(0.7, th))
            ranges = corridor_scene(rng, x, y, th)
        elif rng.random() < 0.7:  # most cycles change a few discs only, as a drive does
            for _ in range(rng.randint(0, 4)):
                ranges[rng.randrange(n_discs)] = random_range(rng)
        else:
            ranges = [random_range(rng) for _ in range(n_discs)]
        if rng.random() < 0.05:
            goal = (x + rng.uniform(-8, 8), y + rng.uniform(-8, 8)) if rng.random() < 0.3 else (
                x + rng.uniform(-3000, 9000), rng.uniform(-3000, 3000))
        as_array = rng.random() < 0.5
        yield (0.1 * k, x, y, th, rng.uniform(-300, 300), rng.uniform(-90, 90),
               np.array(ranges) if as_array else list(ranges),
               goal if rng.random() < 0.3 or k == 0 else None)


CONFIGS = {
    "default": Config(),
    "no_memory": Config(dif=DifConfig(memory=False)),
    "weighted": Config(fusion=FusionConfig(method="weighted")),
    "winner": Config(fusion=FusionConfig(method="winner")),
    "mean": Config(fusion=FusionConfig(method="mean")),
    "priority": Config(fusion=FusionConfig(method="priority", priority_r_half=0.3)),
    "priority_order": Config(fusion=FusionConfig(method="priority",
                                                 priority=("goal", "corridor", "wall", "avoid"))),
    "inverse_dynamics": Config(inverse_dynamics=InverseDynamicsConfig(enabled=True)),
    "relative": Config(supervisor=SupervisorConfig(abrupt_mode="relative", gradual_cycles=2, abrupt_ratio=3.0,
                                                   growth_eps=0.0)),
    "nothing_protected": Config(supervisor=SupervisorConfig(never_eliminate=(),
                                                            gradual_cycles=1)),
    "all_protected": Config(supervisor=SupervisorConfig(
        never_eliminate=("corridor", "goal", "avoid", "wall"))),
}


def run_both(cfg: Config, seed: int, n: int, poses: Any = P2DX) -> tuple[int, set[str]]:
    """Both cores over the same inputs, with new legs and resets between; returns the records
    compared and the notes seen. Each controller must have been active in some cycles."""
    rng = random.Random(seed)
    py_core, c_core = FusionCore(cfg, poses, use_c=False), FusionCore(cfg, poses, use_c=True)
    assert c_core.uses_c and not py_core.uses_c
    notes: set[str] = set()
    count = 0
    active = dict.fromkeys(("corridor", "goal", "avoid", "wall"), 0)
    for k, args in enumerate(random_inputs(rng, n, len(poses))):
        if k and rng.random() < 0.02:
            leg, new_phase = rng.randrange(5), rng.random() < 0.8
            py_core.start_leg(leg, new_phase)
            c_core.start_leg(leg, new_phase)
        if k and rng.random() < 0.005:
            py_core.reset()
            c_core.reset()
        a, b = py_core.step(*args), c_core.step(*args)
        assert isinstance(b, CycleRecord)
        assert bits(a) == bits(b), (seed, k, a, b)
        notes.update(note.split(":")[0] for note in a.notes)
        for out in a.controllers:
            active[out.name] += out.active
        count += 1
    assert min(active.values()) >= n // 50, active
    return count, notes


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_c_cycle_gives_the_python_records_bit_for_bit(name: str) -> None:
    seen: set[str] = set()
    for seed in range(4):
        _, notes = run_both(CONFIGS[name], 1000 * seed + len(name), 600)
        seen |= notes
    # the supervisor's branches all ran: leaving context (a note unless every controller is
    # protected), phases from outside, abrupt and gradual growth where the settings allow
    assert "new_phase" in seen, seen
    assert ("out_of_context" in seen) is (name != "all_protected"), seen
    if name in ("default", "relative"):
        assert "abrupt" in seen, seen
    if name in ("nothing_protected", "relative"):
        assert "gradual" in seen, seen


def test_the_c_cycle_reads_the_p3dx_geometry_too() -> None:
    poses = params_for("p3dx").sonar_poses
    count, _ = run_both(Config(), 7, 500, poses)
    assert count == 500


def test_the_c_cycle_on_a_recorded_mission() -> None:
    """The cycles of an office mission on the batch link, replayed through both cores."""
    from p2dx_benchmarks.cycle_bench import CycleBenchOptions, corridor_inputs

    inputs = corridor_inputs(1500, CycleBenchOptions())
    cfg = Config()
    py_core = FusionCore(cfg, P2DX, use_c=False)
    c_core = FusionCore(cfg, P2DX, use_c=True)
    for core in (py_core, c_core):
        core.set_goal((inputs[-1].x_mm + 2000.0, 0.0))
    for c in inputs:
        a = py_core.step(c.t, c.x_mm, c.y_mm, c.th_rad, c.v_mm_s, c.w_deg_s, c.ranges_mm)
        b = c_core.step(c.t, c.x_mm, c.y_mm, c.th_rad, c.v_mm_s, c.w_deg_s, c.ranges_mm)
        assert bits(a) == bits(b)


def test_the_c_hypot_is_math_hypot_bit_for_bit() -> None:
    rng = random.Random(5)
    for _ in range(100_000):
        a = rng.uniform(-1e4, 1e4) * 10.0 ** rng.uniform(-8, 0)
        b = rng.uniform(-1e4, 1e4) * 10.0 ** rng.uniform(-8, 0)
        assert struct.pack("<d", c_hypot(a, b)) == struct.pack("<d", math.hypot(a, b)), (a, b)
    for a, b in [(0.0, -0.0), (3.0, 4.0), (math.inf, math.nan), (math.nan, 2.0), (5e-324, 1e-310),
                 (1e308, 1e308), (-7.0, 0.0)]:
        assert struct.pack("<d", c_hypot(a, b)) == struct.pack("<d", math.hypot(a, b)), (a, b)


def test_the_c_cycle_refuses_what_the_python_one_refuses() -> None:
    for use_c in (False, True):
        core = FusionCore(Config(), P2DX, use_c=use_c)
        with pytest.raises(ValueError, match="expected 16 sonar ranges, got 15"):
            core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(15, 1000.0), (1000.0, 0.0))
        with pytest.raises(ValueError, match="expected 16 sonar ranges, got 3"):
            core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [1.0, 2.0, 3.0], (1000.0, 0.0))
        ranges = np.full(16, 1000.0)
        ranges[0] = -5.0  # a negative range: the product under the fuzzy block's root
        with pytest.raises(ValueError, match="math domain error"):
            core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ranges, (1000.0, 0.0))


def test_the_default_core_is_the_c_one_unless_turned_off() -> None:
    core = FusionCore(Config(), P2DX)
    assert core.uses_c is core_module.C_CORE
    assert built("fusion_runtime.fusion._cycle") is not None  # the install builds it
    if pure_python():
        assert not core.uses_c and core.engine == "python"
        assert core.engine_reason == "the C cycle is disabled by P2DX_PURE_PYTHON=1"
    else:
        assert core_module.C_CORE and core.engine == "c"


def test_the_c_cycle_runs_only_what_it_implements() -> None:
    """A controller or a method the C does not have, or the four in another order: the
    Python cycle, and the reason names it; use_c=True refuses them."""
    five = Config(fusion=FusionConfig(
        controllers=("corridor", "goal", "avoid", "wall", "tests.fusion.test_cycle_c:Idle")))
    core = FusionCore(five, P2DX)
    assert core.engine == "python" and core.names[-1] == "idle"
    assert core.describe_engine() == ("fusion cycle: python (controller "
                                      "'tests.fusion.test_cycle_c:Idle' is not in the C cycle)")
    rec = core.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(16, 1000.0), (3000.0, 0.0))
    assert [c.name for c in rec.controllers][-1] == "idle" and not rec.controllers[-1].active
    reordered = Config(fusion=FusionConfig(controllers=("goal", "corridor", "avoid", "wall")))
    assert fusion_engine(reordered)[0] == "python"
    assert "not the C cycle's corridor, goal, avoid, wall" in fusion_engine(reordered)[1]
    with pytest.raises(RuntimeError, match="cannot run this configuration"):
        FusionCore(five, P2DX, use_c=True)


class Idle:
    """A controller that is never in context (for the engine choice)."""

    name = "idle"

    def __init__(self, cfg: object) -> None:
        pass

    def command(self, percept: object, pose: object, goal: object) -> ControllerCommand:
        return ControllerCommand(0.0, 0.0, 0.0, False)

    def covariance(self, percept: object, fuzzy_r: object) -> tuple[float, float]:
        return 1.0, 1.0


def test_a_bad_engine_parameter_names_itself() -> None:
    from fusion_runtime.fusion._cycle import Engine
    from fusion_runtime.records import ControllerOutput

    params = FusionCore(Config(), P2DX, use_c=False)._engine_params()
    for key, value, error, match in [
        ("wall_k", None, KeyError, "engine parameter wall_k missing"),
        ("method", 7.0, ValueError, "engine parameter method out of range"),
        ("gradual_cycles", 2.5, ValueError, "engine parameter gradual_cycles out of range"),
        ("d_min_discs", (2, 40), ValueError, "d_min_discs: index out of range"),
        ("breakpoints", (1.0, 2.0), ValueError, "breakpoints: 2 values"),
    ]:
        bad = dict(params)
        if value is None:
            del bad[key]
        else:
            bad[key] = value
        with pytest.raises(error, match=match):
            Engine(bad, CycleRecord, ControllerOutput, ("corridor", "goal", "avoid", "wall"))
    Engine(params, CycleRecord, ControllerOutput, ("corridor", "goal", "avoid", "wall"))


def test_the_engine_builds_records_it_cannot_fill_by_calling_their_class() -> None:
    """The engine fills CycleRecord and ControllerOutput through their slots; classes that
    are not slotted records (or check themselves in __post_init__) are called instead, with
    the same values, and a check that fails there reaches the caller."""
    import dataclasses

    from fusion_runtime.fusion._cycle import Engine
    from fusion_runtime.records import ControllerOutput

    names = ("corridor", "goal", "avoid", "wall")
    PlainRecord = dataclasses.make_dataclass(  # noqa: N806 - a class
        "PlainRecord", [f.name for f in dataclasses.fields(CycleRecord)])
    PlainOutput = dataclasses.make_dataclass(  # noqa: N806
        "PlainOutput", [f.name for f in dataclasses.fields(ControllerOutput)])
    params = FusionCore(Config(), P2DX, use_c=False)._engine_params()
    slots, plain = Engine(params, CycleRecord, ControllerOutput, names), Engine(
        params, PlainRecord, PlainOutput, names)
    ranges = [900.0, 1200.0, 2500.0, 3000.0, 3100.0, 2400.0, 1100.0, 800.0] + [5000.0] * 8
    for k in range(40):
        args = (k, 0.1 * k, 10.0 * k, 0.0, 0.0, 200.0, 0.0, ranges, 4000.0, 500.0, -1)
        a, b = slots.step(*args), plain.step(*args)
        assert type(a) is CycleRecord and type(b) is PlainRecord
        assert dataclasses.astuple(a) == dataclasses.astuple(b)
        assert all(type(o) is ControllerOutput for o in a.controllers)

    @dataclasses.dataclass(frozen=True, slots=True)
    class Refusing:
        name: str
        v_mm_s: float
        w_deg_s: float
        energy: float
        in_context: bool
        covariance_v: float
        covariance_w: float
        active: bool

        def __post_init__(self) -> None:
            raise ValueError("refused")

    with pytest.raises(ValueError, match="refused"):
        Engine(params, CycleRecord, Refusing, names).step(
            0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ranges, 4000.0, 500.0, -1)
