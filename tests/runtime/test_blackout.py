"""What the robot drove while the link was down: the motion model by hand, and the pose after
a reconnect against the emulator's truth (close_reopen on random offices, batch link)."""

from __future__ import annotations

import bisect
import json
import math
from pathlib import Path

import pytest

from fusion_runtime.blackout import coast, unseen_motion
from p2dx_benchmarks.faults import MIXES, run_one


def test_a_controller_that_closed_slows_down_after_the_lag() -> None:
    # 300 mm/s for 0.2 s, then 300 mm/s at 300 mm/s^2 takes 1 s and 150 mm
    (fwd, left, turn), bound = coast(300.0, 0.0, 0.2, 300.0, 100.0, gap_s=1.5)
    assert fwd == pytest.approx(60.0 + 150.0, rel=1e-2) and left == 0.0 and turn == 0.0
    assert bound == pytest.approx(210.0)
    # the link back before it has stopped: 0.5 s of slowing covers 150 - 37.5 mm
    assert coast(300.0, 0.0, 0.2, 300.0, 100.0, gap_s=0.7)[0][0] == pytest.approx(60.0 + 112.5,
                                                                          rel=1e-2)
    # backwards is the mirror image
    assert coast(-300.0, 0.0, 0.2, 300.0, 100.0, gap_s=1.5)[0][0] == pytest.approx(-210.0, rel=1e-2)
    assert coast(300.0, 30.0, 0.2, 300.0, 100.0, gap_s=0.0) == ((0.0, 0.0, 0.0), 0.0)


def test_a_controller_found_open_drives_until_its_watchdog() -> None:
    # 2 s at 200 mm/s, then 200 mm/s at 300 mm/s^2: 400 + 66.7 mm
    (fwd, _, _), bound = coast(200.0, 0.0, 2.0, 300.0, 100.0, gap_s=5.0)
    # the integrator (50 steps) against the closed form, and the bound itself exact
    assert fwd == pytest.approx(400.0 + 200.0 ** 2 / 600.0, rel=1e-2)
    assert bound == pytest.approx(400.0 + 200.0 ** 2 / 600.0)


def test_the_gap_model_tells_a_closed_controller_from_one_found_open() -> None:
    # the last SIP at 300 mm/s, the next link's first SIP 5 s later; the host had set a
    # 600 mm/s^2 stop, the controller's default after a close is 300 mm/s^2
    rates, closed = (600.0, 200.0), (300.0, 100.0)
    # closed: 0.2 s on (60 mm), then its default stop (150 mm)
    fwd = unseen_motion(300.0, 0.0, False, 5.0, 2.0, 0.2, rates, closed)[0]
    assert fwd == pytest.approx(60.0 + 150.0, rel=1e-2)
    # found open: on until the 2 s watchdog (600 mm), then the stop in force (75 mm)
    fwd = unseen_motion(300.0, 0.0, True, 5.0, 2.0, 0.2, rates, closed)[0]
    assert fwd == pytest.approx(600.0 + 75.0, rel=1e-2)
    # found open with no watchdog, back after 1 s: it drove the whole gap
    fwd = unseen_motion(300.0, 0.0, True, 1.0, 0.0, 0.2, rates, closed)[0]
    assert fwd == pytest.approx(300.0, rel=1e-2)


def test_a_turning_robot_ends_on_the_arc_and_turn_and_travel_stop_each_in_its_time() -> None:
    # 90 deg/s for 1 s at 300 mm/s with no slowing left: a quarter circle of radius 191 mm
    (fwd, left, turn), _ = coast(300.0, 90.0, 1.0, 300.0, 100.0, gap_s=1.0)
    r = 300.0 / math.radians(90.0)
    assert turn == pytest.approx(math.pi / 2.0)
    assert fwd == pytest.approx(r, rel=1e-3) and left == pytest.approx(r, rel=1e-3)
    # stopping at once from 30 deg/s at 100 deg/s^2 turns 4.5 deg, whatever the travel does
    (_, _, turn), _ = coast(300.0, 30.0, 0.0, 300.0, 100.0)
    assert math.degrees(turn) == pytest.approx(4.5, rel=1e-3)


def _pose_error_after_reconnect(run: Path) -> tuple[float, float]:
    """The believed pose 0.5 s after the reconnect against the truth (mm, deg). Cycle times
    are the controller's clock since the mission began, truth times the emulator's: their
    offset is the one that best lays the first 14 s of believed poses on the truth."""
    cycles = [json.loads(line) for line in (run / "cycles.jsonl").open()]
    truth = [json.loads(line) for line in (run / "truth.jsonl").open()]
    times = [r["t"] for r in truth]

    def at(t: float, offset: float) -> tuple[dict[str, float], dict[str, float]]:
        c = min(cycles, key=lambda r: abs(r["t"] - t))
        return c, truth[min(bisect.bisect_left(times, c["t"] + offset), len(truth) - 1)]

    def pos_err(c: dict[str, float], q: dict[str, float]) -> float:
        return math.hypot(c["x_mm"] - q["x_mm"], c["y_mm"] - q["y_mm"])

    offset = min((k * 0.02 for k in range(50)),
                 key=lambda o: sum(pos_err(*at(t, o)) for t in range(3, 14)))
    gap = next(b["t"] for a, b in zip(cycles, cycles[1:], strict=False) if b["t"] - a["t"] > 0.5)
    c, q = at(gap + 0.5, offset)
    dth = math.atan2(math.sin(c["th_rad"] - q["th_rad"]), math.cos(c["th_rad"] - q["th_rad"]))
    return pos_err(c, q), math.degrees(dth)


@pytest.mark.parametrize("seed", [8210, 8227, 8237])
def test_after_a_reconnect_the_pose_is_where_the_robot_is(seed: int, tmp_path: Path) -> None:
    # offices where the robot was turning when the link closed: before the motion model the
    # pose was 150 mm short and 9-15 degrees off
    mix = next(m for m in MIXES if m.name == "close_reopen")
    run_one(mix, seed, tmp_path, link="batch", files=True, world="random")
    err_mm, err_deg = _pose_error_after_reconnect(tmp_path / f"close_reopen-{seed}")
    print(f"seed {seed}: {err_mm:.0f} mm, {err_deg:.1f} deg after the reconnect")
    assert err_mm < 30.0 and abs(err_deg) < 4.0
