"""Navigation through the real emulator over a pty (lockstep): the office experiment against the
paper's Table 3, the other built-in worlds, and each controller alone in its own world."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from fusion_runtime.config import CONTROLLER_NAMES, Config, DifConfig
from fusion_runtime.experiments.office import DemoOptions, DemoResult, run_office_mission

PAPER_SAFETY_MM = 172.0  # Table 3 of the paper
PAPER_VELOCITY_MM_S = 293.0
PAPER_SMOOTHNESS_DEG = 0.89


def _cfg(alone: str | None = None) -> Config:
    """Default config without telemetry; ``alone``: every other controller weighs R x 1e9 and
    the DIF is memoryless, so the fused command is that controller's whenever it is in context."""
    cfg = Config()
    cfg = cfg.model_copy(update={"telemetry": cfg.telemetry.model_copy(update={"enabled": False})})
    if alone is None:
        return cfg
    cc = cfg.controllers
    subs = {}
    for name in CONTROLLER_NAMES:
        if name != alone:
            sub = getattr(cc, name)
            subs[name] = sub.model_copy(update={"r_scale_v": 1e9, "r_scale_w": 1e9})
    return cfg.model_copy(update={"controllers": cc.model_copy(update=subs),
                                  "dif": DifConfig(memory=False)})


def _run(tmp_path: Path, world: str, goal: tuple[float, float] | None = None,
         alone: str | None = None, start: str | None = None) -> DemoResult:
    opts = DemoOptions(world=world, goal=goal, cfg=_cfg(alone), out_dir=tmp_path / world,
                       quiet=True, start=start)
    return run_office_mission(opts)


def _cycles(res: DemoResult) -> list[dict[str, Any]]:
    with (res.out_dir / "cycles.jsonl").open(encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def _energies(cycles: list[dict[str, Any]], name: str) -> list[float]:
    """The controller's energy on the cycles it was active (in context, not eliminated)."""
    out = []
    for c in cycles:
        for ctl in c["controllers"]:
            if ctl["name"] == name and ctl["active"]:
                out.append(float(ctl["energy"]))
    return out


def _energy_decreases(energies: list[float], min_cycles: int) -> None:
    assert len(energies) >= min_cycles
    q = len(energies) // 4
    first = sum(energies[:q]) / q
    last = sum(energies[-q:]) / q
    assert last < 0.5 * first, (first, last)


def test_office_beats_the_paper(tmp_path: Path) -> None:
    res = _run(tmp_path, "office")
    m = res.metrics
    assert res.exit_code == 0
    assert m["goal_reached"] is True and m["collisions"] == 0
    assert m["safety_mm"] > PAPER_SAFETY_MM
    assert m["average_velocity_mm_s"] >= PAPER_VELOCITY_MM_S
    assert m["smoothness_deg"] < PAPER_SMOOTHNESS_DEG
    assert m["final_error_m"] < 0.15
    # Ground truth, measured by the emulator: the host saw a subset of the emulator's readings
    # (rounded to the 1 mm range unit), so its least range cannot be below the emulator's.
    truth = m["truth"]
    assert m["safety_mm"] >= truth["safety_mm"] - 1.0
    # the body never touched a solid, and the true stop is where odometry says (no odometry error)
    assert truth["clearance_min_mm"] > 0
    assert truth["clearance_min_mm"] <= truth["safety_mm"]  # sonar discs sit inside the body
    assert m["final_error_true_m"] == pytest.approx(m["final_error_m"], abs=0.05)
    assert truth["smoothness_deg"] == pytest.approx(m["smoothness_deg"], abs=0.1)
    # every controller took part: the corridor, the open stretch, the boxes, the turn
    cycles = _cycles(res)
    for name in CONTROLLER_NAMES:
        assert len(_energies(cycles, name)) > 10, name


@pytest.mark.parametrize(("world", "goal"), [
    ("corridor", (15000.0, 0.0)),
    ("open_room", (6000.0, 3000.0)),
    ("cluttered", None),
    ("wall", None),
])
def test_builtin_worlds_reach_their_goal(tmp_path: Path, world: str,
                                         goal: tuple[float, float] | None) -> None:
    res = _run(tmp_path, world, goal)
    m = res.metrics
    assert (res.exit_code, m["goal_reached"], m["collisions"]) == (0, True, 0)
    assert m["final_error_true_m"] < 0.15


def test_goal_alone_converges_in_open_room(tmp_path: Path) -> None:
    res = _run(tmp_path, "open_room", (6000.0, 3000.0), alone="goal")
    assert (res.metrics["goal_reached"], res.metrics["collisions"]) == (True, 0)
    cycles = _cycles(res)
    assert all(not ctl["active"] for c in cycles for ctl in c["controllers"]
               if ctl["name"] != "goal")  # nothing else in context in an empty room
    e = _energies(cycles, "goal")
    _energy_decreases(e, 50)
    assert e[-1] < 0.01 * e[0]


def test_wall_alone_holds_d_ref(tmp_path: Path) -> None:
    cfg = Config()
    d_ref = cfg.controllers.wall.d_ref_mm
    res = _run(tmp_path, "wall", alone="wall")
    assert (res.metrics["goal_reached"], res.metrics["collisions"]) == (True, 0)
    cycles = _cycles(res)
    e = _energies(cycles, "wall")
    _energy_decreases(e, 50)
    # the wall is y = -800 mm: d_ref from it is y = d_ref - 800, held before the handover
    held = [c for c in cycles
            if any(ctl["name"] == "wall" and ctl["active"] for ctl in c["controllers"])]
    assert held[0]["y_mm"] == pytest.approx(0.0, abs=5.0)  # starts 200 mm inside d_ref
    y_last = held[-1]["y_mm"]
    assert abs((y_last + 800.0) - d_ref) < _dead_band_mm(cfg) + 15.0


def _dead_band_mm(cfg: Config) -> float:
    """RVEL is whole deg/s: the soft line law asks for less than 0.5 deg/s (rounded to 0) while
    |e| < 0.5 deg/s * e0^2 / v, i.e. ~65 mm with the defaults; the offset settles inside."""
    w = cfg.controllers.wall
    return math.radians(0.5) * w.e0_mm ** 2 / w.v_mm_s


def test_corridor_alone_centres_from_an_offset(tmp_path: Path) -> None:
    res = _run(tmp_path, "corridor", (15000.0, 0.0), alone="corridor", start="0,0.4,0")
    assert (res.metrics["goal_reached"], res.metrics["collisions"]) == (True, 0)
    cycles = _cycles(res)
    e = _energies(cycles, "corridor")
    _energy_decreases(e, 50)
    held = [c for c in cycles
            if any(ctl["name"] == "corridor" and ctl["active"] for ctl in c["controllers"])]
    assert held[0]["y_mm"] == pytest.approx(400.0, abs=20.0)
    assert abs(held[-1]["y_mm"]) < _dead_band_mm(Config()) + 15.0  # same e0, v as R4


def test_avoid_passes_boxes_without_contact(tmp_path: Path) -> None:
    res = _run(tmp_path, "cluttered", alone="avoid")
    m = res.metrics
    assert m["collisions"] == 0
    assert m["goal_reached"] is True
    cycles = _cycles(res)
    # V of R3 is not monotone over a run (each obstacle entering the path starts an episode and
    # V = psi^2 (d_safe/d)^2 / 2 grows while the robot closes in; see docs/controllers.md).
    # What holds: within an episode the robot passes on one side, it does not dither.
    episodes: list[list[float]] = [[]]
    for c in cycles:
        ctl = next(x for x in c["controllers"] if x["name"] == "avoid")
        if ctl["active"]:
            episodes[-1].append(float(ctl["w_deg_s"]))
        elif episodes[-1]:
            episodes.append([])
    long = [e for e in episodes if len(e) >= 5]
    assert len(long) >= 3
    for e in long:
        assert all(w < 0 for w in e) or all(w > 0 for w in e), e
    assert m["safety_mm"] > 250.0
