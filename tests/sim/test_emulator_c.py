"""The C twins of the emulator block's bookkeeping against their Python loops, over random
inputs: where a block ends (event_steps) and which sonar discs fire at which step (firings),
with POLLING orders, silenced arrays, staggered arrays, the sonar off and long gaps. The
ground-truth row written directly equals json.dumps of the record."""

from __future__ import annotations

import json
import math
import random

import pytest

from p2dx_maps.worlds import load_world
from sim_device import _emulator as _block
from sim_device import emulator as emulator_module
from sim_device import sonar as sonar_module
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.sonar import SonarArray
from tests.support.c_twins import use_built_c


def test_event_steps_ends_where_the_python_loop_does() -> None:
    rng = random.Random(5)
    for _ in range(20000):
        dt = rng.choice((0.01, 0.005, 0.02, 0.0333))
        t = rng.uniform(0.0, 500.0)
        st = rng.uniform(0.0, t)
        args = (t, st, dt, rng.randint(0, 40),
                t + rng.uniform(-0.01, 0.3),
                rng.choice((math.inf, st + rng.uniform(-0.01, 0.3))),
                t - rng.uniform(0.0, 2.5),
                rng.choice((math.inf, 2.0)))
        assert _block.event_steps(*args) == emulator_module._event_steps_py(*args)


def _pair(seed: int) -> tuple[SonarArray, SonarArray]:
    rng = random.Random(seed)
    poses = [(0.0, 0.0, 30.0 * k) for k in range(rng.choice((8, 16, 12)))]
    kw = {"firing_period_s": rng.choice((0.04, 0.025, 0.1)),
          "stagger_s": rng.choice((0.0, 0.02, 0.013)), "t0_s": rng.uniform(0.0, 3.0),
          "model": "single"}
    return SonarArray(poses, **kw), SonarArray(poses, **kw)


@pytest.mark.parametrize("seed", range(12))
def test_firings_are_the_python_schedules(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of random length at random gaps, with the firing order, the sonar switch and
    resets changed between them: the same (time, pose, readings) and the same state."""
    world = load_world("office")
    use_built_c(monkeypatch, "emulator")
    c_side, py_side = _pair(seed)
    rng = random.Random(100 + seed)
    t = c_side._t0 - rng.uniform(0.0, 0.2)
    dt = 0.01
    for _ in range(300):
        n = rng.randint(0, 25)
        poses = [(1000.0 + 3.0 * i, 2000.0, 0.01 * i) for i in range(n)]
        got = c_side.advance_steps(t, dt, poses, world)
        monkeypatch.setattr(sonar_module, "_firings", None)
        want = py_side.advance_steps(t, dt, poses, world)
        monkeypatch.undo()
        use_built_c(monkeypatch, "emulator")
        assert got == want
        assert (c_side._k, c_side._pos, c_side.quiet_until) == (
            py_side._k, py_side._pos, py_side.quiet_until)
        assert c_side.take_new() == py_side.take_new()
        for _ in range(n):
            t += dt
        t += rng.choice((0.0, 0.0, 0.0, rng.uniform(0.0, 3.0)))  # a gap: one round at most
        event = rng.random()
        if event < 0.05:
            order = bytes(rng.sample(range(1, c_side.n_discs + 1), rng.randint(0, 6)))
            c_side.set_sequence(order)
            py_side.set_sequence(order)
        elif event < 0.08:
            c_side.enabled = py_side.enabled = not c_side.enabled
        elif event < 0.1:
            c_side.reset(t)
            py_side.reset(t)


def test_firings_refuses_malformed_schedules() -> None:
    with pytest.raises(ValueError):
        _block.firings(0.0, 0.01, 3, [0.0, 0.0], [0], [0, 0], [[0], [1]], 0.04, True, 0.0)
    with pytest.raises(TypeError):
        _block.firings(0.0, 0.01, 3, (0.0,), [0], [0], [[0]], 0.04, True, 0.0)
    with pytest.raises(TypeError):
        _block.firings(0.0, 0.01, 3, [0.0], [0], [0], [(0,)], 0.04, True, 0.0)
    with pytest.raises(TypeError):
        _block.event_steps(0.0, 0.0, 0.01)


@pytest.mark.parametrize("state", [
    {"collisions": 0, "in_contact": False, "stall": False, "ranges": [math.inf] * 16},
    {"collisions": 3, "in_contact": True, "stall": True, "ranges": [864.0] * 16},
    {"collisions": 1, "in_contact": False, "stall": True, "ranges": [5000.0, 123.456789] * 8},
])
def test_the_truth_row_is_what_json_dumps_writes(state: dict) -> None:
    """Written directly, the row is json.dumps of the record byte for byte (floats as repr,
    bools, null for no echo and for nothing within the clearance radius), parsed back the
    same."""
    class Sink:
        line = ""

        def write(self, s: str) -> None:
            Sink.line = s

    emu = Emulator(EmulatorSettings(world="office", pose=(2500, 1800, 33.0)), truth=Sink())  # type: ignore[arg-type]
    emu.t = 12.3456789
    emu.robot.collisions = state["collisions"]
    emu.robot.in_contact = state["in_contact"]
    emu.robot.stall_left = state["stall"]
    emu.device.last_ranges_mm = list(state["ranges"])
    emu.write_truth()
    x, y, th = emu.robot.true_pose
    clearance = emu.robot.clearance_mm(emu.world)
    least = min(state["ranges"])
    rec = {"t": round(emu.t, 6), "x_mm": x, "y_mm": y, "th_rad": th,
           "collisions": state["collisions"], "in_contact": state["in_contact"],
           "stall": state["stall"],
           "clearance_mm": round(clearance, 1) if math.isfinite(clearance) else None,
           "sonar_min_mm": round(least, 1) if math.isfinite(least) else None}
    assert Sink.line == json.dumps(rec) + "\n"
    assert json.loads(Sink.line) == rec
    assert list(rec) == list(emulator_module.TRUTH_KEYS)


def test_truth_numbers_outside_the_finite_range_are_written_as_json_does() -> None:
    for v in (math.inf, -math.inf, math.nan, 0.1, -0.0, 1e300, 5):
        assert emulator_module._json_number(v) == json.dumps(v)


def _sip_args(rng: random.Random, readings: list[tuple[int, float]],
              last: list[float]) -> tuple:
    def near_half(scale: float, conv: float) -> float:
        # values whose conversion lands on .5 exactly test round-half-to-even
        return (rng.randint(-200000, 200000) + rng.choice((0.0, 0.5, 0.25))) * conv \
            if rng.random() < 0.5 else rng.uniform(-scale, scale)

    dist, vel = rng.choice((1.0, 0.5, 0.25)), rng.choice((1.0, 0.5))
    return (near_half(1e6, dist), near_half(1e6, dist), rng.uniform(-40.0, 40.0),
            near_half(900.0, vel), near_half(900.0, vel), rng.uniform(0.0, 5e6), dist, vel,
            rng.choice((0.0056, 0.0034)), rng.choice((0.268, 1.0)), rng.choice((5000, 0xFFFF)),
            readings, last)


def test_the_sip_values_are_the_python_values_on_random_states() -> None:
    """Poses far from the origin (XPOS wraps), headings of many turns, wheel speeds past
    int16 (clamped), halves that round to even, ranges past the largest raw range."""
    from sim_device import device as device_module

    rng = random.Random(21)
    for _ in range(5000):
        readings = [(rng.randrange(16), rng.choice((rng.uniform(100.0, 5000.0),
                                                    (rng.randint(1, 20000) + 0.5) * 0.268)))
                    for _ in range(rng.randint(0, 6))]
        last_c, last_py = [math.inf] * 16, [math.inf] * 16
        args = _sip_args(rng, readings, last_c)
        got = _block.sip_values(*args)
        want = device_module._sip_values_python(*args[:-1], last_py)
        assert got == want
        assert [type(v) for v in got[1:8]] == [int] * 7
        assert last_c == last_py


def test_the_sip_values_leave_what_c_cannot_hold_to_python() -> None:
    """Not finite, or beyond a long long: None, and the Python values decide (here they
    raise as Python's round does); a disc outside the list raises IndexError in both."""
    from sim_device import device as device_module

    base = [1000.0, 2000.0, 0.5, 100.0, 100.0, 3.0, 1.0, 1.0, 0.0056, 0.268, 5000]
    for i, bad in ((0, math.inf), (1, math.nan), (3, 1e300), (5, math.inf)):
        args = base[:i] + [bad] + base[i + 1:]
        assert _block.sip_values(*args, [], [0.0] * 16) is None
        if math.isfinite(bad):  # a huge wheel speed: Python's big int, clamped to int16
            assert device_module._sip_values_python(*args, [], [0.0] * 16)[4] == 32767
            continue
        with pytest.raises((OverflowError, ValueError)):
            device_module._sip_values_python(*args, [], [0.0] * 16)
    assert _block.sip_values(*base, [(2, math.inf)], [0.0] * 16) is None
    for readings in ([(16, 500.0)], [(-17, 500.0)]):
        with pytest.raises(IndexError):
            _block.sip_values(*base, readings, [0.0] * 16)
        with pytest.raises(IndexError):
            device_module._sip_values_python(*base, readings, [0.0] * 16)
    with pytest.raises(TypeError):
        _block.sip_values(*base, [(2, 500.0)], (0.0,) * 16)
