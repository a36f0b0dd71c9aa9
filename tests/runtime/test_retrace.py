"""Backing out the way the robot came (fusion_runtime/retrace.py): the trail by hand, the
reverse pursuit on a unicycle integrated here, and a mission in an L-shaped dead end on the
batch link against the emulator's truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fusion_runtime.config import with_overrides
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from fusion_runtime.retrace import Retrace, StuckWatch, Trail
from p2dx_benchmarks.suite_mission import mission_config


def _drive_trail(points: list[tuple[float, float]], v: float = 200.0) -> Trail:
    trail = Trail(keep_mm=1500.0)
    for x, y in points:
        trail.add(x, y, v)
    return trail


def _segment_distance(p: tuple[float, float], a: tuple[float, float],
                      b: tuple[float, float]) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    if dx == 0.0 and dy == 0.0:
        return math.hypot(p[0] - ax, p[1] - ay)
    u = max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(p[0] - ax - u * dx, p[1] - ay - u * dy)


def test_the_trail_keeps_the_last_of_the_way_and_backing_up_cuts_it() -> None:
    # 2 m east in 10 mm steps: the trail keeps the last 1.5 m, a point each 25 mm or more
    trail = _drive_trail([(float(x), 0.0) for x in range(0, 2001, 10)])
    assert trail.length_mm == pytest.approx(1500.0, abs=30.0)
    back = trail.back(600.0)
    assert back[0][0] >= 1975.0 and back[0][1] == 0.0
    assert back[-1][0] == pytest.approx(1400.0, abs=25.0)
    assert all(a[0] > b[0] for a, b in zip(back, back[1:], strict=False))  # newest first
    # backing up 300 mm along it: the trail ends where the axle now is
    for x in range(1990, 1699, -10):
        trail.add(float(x), 0.0, -150.0)
    assert trail.back(50.0)[0][0] == pytest.approx(1700.0, abs=25.0)
    assert trail.length_mm == pytest.approx(1200.0, abs=50.0)
    # a turn on the spot's noise is not backing up
    trail.add(1700.0, 0.0, -5.0)
    assert trail.length_mm == pytest.approx(1200.0, abs=50.0)
    # backing away from the trail altogether drops it
    trail.add(1700.0, 400.0, -150.0)
    assert trail.length_mm == 0.0


def test_the_retrace_backs_round_a_corner_on_the_way_it_came() -> None:
    # the way in: 600 mm east, a quarter circle of 400 mm radius to the left, 400 mm north
    way = [(float(x), 0.0) for x in range(0, 601, 10)]
    way += [(600.0 + 400.0 * math.sin(a / 100), 400.0 - 400.0 * math.cos(a / 100))
            for a in range(0, 158)]
    way += [(1000.0, 400.0 + float(y)) for y in range(0, 401, 10)]
    trail = _drive_trail(way)
    path = trail.back(1500.0)
    # the robot at the end of the way in, heading north; a unicycle at 10 Hz
    x, y, th = 1000.0, 800.0, math.pi / 2.0
    rec = Retrace(path, 150.0, 0.0)
    t, worst, v, w = 0.0, 0.0, 0.0, 0.0
    while True:
        cmd = rec.command(x, y, th, t, (v, w))
        if cmd is None:
            break
        v, w = cmd
        assert v <= 0.0 and abs(w) <= 25.0
        th += math.radians(w) * 0.1
        x += v * math.cos(th) * 0.1
        y += v * math.sin(th) * 0.1
        t += 0.1
        worst = max(worst, min(_segment_distance((x, y), a, b)
                               for a, b in zip(way, way[1:], strict=False)))
    assert t < rec.limit_s
    assert math.dist((x, y), path[-1]) <= 40.0  # the far end of the 1.5 m retraced
    assert worst < 40.0  # the axle kept to the way in
    assert math.degrees(th) == pytest.approx(0.0, abs=20.0)  # facing east again, as it was


def test_a_robot_still_moving_is_stopped_first_and_a_way_ahead_is_no_way_back() -> None:
    path = [(float(x), 0.0) for x in range(1000, -1, -50)]
    rec = Retrace(path, 150.0, 0.0)
    assert rec.command(1000.0, 0.0, 0.0, 0.0, (120.0, 0.0)) == (0.0, 0.0)
    v, w = rec.command(1000.0, 0.0, 0.0, 0.1, (0.0, 0.0)) or (0.0, 0.0)
    assert v == -150.0 and w == pytest.approx(0.0)
    # facing the other way the trail lies ahead: that is not backing out
    assert Retrace(path, 150.0, 0.0).command(1000.0, 0.0, math.pi, 0.0) is None
    # turned 45 deg on the spot since it drove in: backing out would swing the rear round
    turned = Retrace(path, 150.0, 0.0)
    assert not turned.starts(1000.0, 0.0, math.radians(45.0))
    assert turned.command(1000.0, 0.0, math.radians(45.0), 0.0) is None
    assert Retrace(path, 150.0, 0.0).starts(1000.0, 0.0, math.radians(10.0))
    # told to align, it turns back on the spot first (clockwise here), then backs out
    turned.align()
    assert turned.align_rad(1000.0, 0.0, math.radians(45.0)) == pytest.approx(
        math.radians(-45.0), abs=1e-9)
    v, w = turned.command(1000.0, 0.0, math.radians(45.0), 0.0) or (1.0, 0.0)
    assert v == 0.0 and w == -20.0
    v, w = turned.command(1000.0, 0.0, math.radians(5.0), 0.5) or (0.0, 0.0)
    assert v < 0.0
    # 200 mm beside the trail: lost
    assert Retrace(path, 150.0, 0.0).command(500.0, 200.0, 0.0, 0.0) is None


def test_the_watch_fires_for_a_robot_held_where_it_stands_only() -> None:
    watch = StuckWatch(after_s=10.0, reach_mm=100.0)
    # creeping 20 mm/s: 200 mm in 10 s, never held
    assert not any(watch.stuck(k / 10, 2.0 * k, 0.0) for k in range(200))
    # rocking 60 mm to and fro: held, once after 10 s, then afresh
    fired = [k for k in range(250) if watch.stuck(k / 10, 60.0 * (k % 2), 0.0)]
    assert fired == [100, 201]


def _dead_end(path: Path) -> Path:
    """A 1.6 m hall and a 700 mm passage east from it that turns north and ends, as .map."""
    lines = [(-2000, -800, -2000, 800), (-2000, 800, 0, 800), (-2000, -800, 0, -800),
             (0, -800, 0, -350), (0, 350, 0, 800), (0, -350, 1850, -350), (0, 350, 1150, 350),
             (1850, -350, 1850, 1100), (1150, 350, 1150, 1100), (1150, 1100, 1850, 1100)]
    head = ["2D-Map", "MinPos: -2000 -800", "MaxPos: 1850 1100", "NumPoints: 0",
            "LineMinPos: -2000 -800", "LineMaxPos: 1850 1100", f"NumLines: {len(lines)}",
            "Resolution: 50", 'Display: "an L-shaped dead end (written for the tests)"',
            'Cairn: RobotHome -1000 0 0 "" ICON "start"', "LINES"]
    path.write_text("\n".join(head + [" ".join(map(str, ln)) for ln in lines] + ["DATA"])
                    + "\n", encoding="utf-8")
    return path


def test_a_robot_held_at_a_dead_end_backs_out_the_way_it_came(tmp_path: Path) -> None:
    # the goal lies beyond the dead end's wall; no routes on the sonar grid, so that what
    # moves the robot out of the corner is the retrace
    world = _dead_end(tmp_path / "dead_end.map")
    cfg = with_overrides(mission_config("dif", 150.0), loop={"replans": 0})
    out = tmp_path / "run"
    res = run_office_mission(DemoOptions(world=str(world), goal=(2500.0, 700.0), cfg=cfg,
                                         out_dir=out, quiet=True, seed=1, link="batch",
                                         files=True, truth=True, require_route=False))
    events = [e for e in res.metrics["safety"]["events"] if e["event"] == "retrace"]
    assert events and events[0]["why"] == "held where it stands"
    rows = [json.loads(line) for line in (out / "truth.jsonl").read_text().splitlines()]
    t0 = events[0]["t"]
    at = min(rows, key=lambda r: abs(r["t"] - t0))
    assert at["y_mm"] > 350.0  # held in the north leg of the passage
    after = [r for r in rows if t0 <= r["t"] <= t0 + 8.0]
    # backed out of the north leg into the east passage, by the truth, without touching
    assert min(r["y_mm"] for r in after) < 200.0
    assert all(not r["in_contact"] for r in after)
    assert min(r["clearance_mm"] for r in after) > 0.0
