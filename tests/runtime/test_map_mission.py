"""Missions on a map: goals and start by name or in the map frame, the start at the Dock, no
route = exit 2 before anything moves, and a lockstep mission through a doorway (the runtime
drives the emulator over a real pty, as `p2dx run --map` against `p2dx sim --lockstep`)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from fusion_runtime.cli.main import main
from fusion_runtime.config import Config
from fusion_runtime.map_mission import MapMissionError, plan_map_mission
from sim_device.emulator import EmulatorSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

TWO_ROOMS = Path(__file__).resolve().parents[1] / "maps" / "data" / "two_rooms.map"
P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def test_named_goal_and_the_dock_as_default_start() -> None:
    m = plan_map_mission(TWO_ROOMS, "desk", None, Config())
    assert (m.goal, m.goal_name) == ((7000.0, 3000.0), "desk")
    assert (m.start, m.start_name) == ((1000.0, 1000.0, 0.0), "Dock")
    assert m.names[-1] == "desk" and len(m.names) == len(m.route.points) - 1
    assert m.expected_drift_mm == pytest.approx(0.02 * m.route.length_mm)
    info = m.run_info(Config())
    assert info["frame"] == "map" and info["route"]["names"] == list(m.names)
    assert plan_map_mission(TWO_ROOMS, "DESK", None, Config()).goal == (7000.0, 3000.0)


def test_goal_and_start_in_map_coordinates_and_start_by_name() -> None:
    m = plan_map_mission(TWO_ROOMS, "7,3", "2,1,90", Config())
    assert m.goal == (7000.0, 3000.0)
    assert m.start[:2] == (2000.0, 1000.0) and m.start[2] == pytest.approx(math.pi / 2)
    w = plan_map_mission(TWO_ROOMS, "Dock", "window", Config())  # a dock is a goal too
    assert w.start == (3000.0, 3000.0, 0.0) and w.goal == (1000.0, 1000.0)


@pytest.mark.parametrize(("goal", "start", "message"), [
    ("nowhere", None, "--goal: no place 'nowhere' in map 'two_rooms'; its places: 'Dock', "
                      "'window'"),
    ("desk", "sofa", "--start: no place 'sofa'"),
    ("store", None, "--goal store: no route to store (9.80, 2.00) m"),
    ("1,2,3", None, "--goal: expected NAME or X,Y"),
    ("desk", "1,1", "--start: expected NAME or X,Y,TH"),
])
def test_bad_goals_and_starts_name_the_problem(goal: str, start: str | None, message: str) -> None:
    with pytest.raises(MapMissionError) as err:
        plan_map_mission(TWO_ROOMS, goal, start, Config())
    assert message in str(err.value)


@pytest.mark.parametrize(("extra", "message"), [
    (["--map", str(TWO_ROOMS), "--goal", "store"], "no route to store"),
    (["--map", "nope.map", "--goal", "desk"], "--map nope.map: map file not found"),
    (["--goal", "1,0", "--start", "Dock"], "--start needs --map"),
])
def test_cli_refuses_before_anything_moves(extra: list[str], message: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    # a port that does not exist: had the mission tried to connect, it would exit 1
    assert main(["run", "--port", "/dev/ttyNOPE0", "--no-telemetry", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert "ttyNOPE0" not in err


def test_lockstep_mission_through_the_doorway_from_the_dock(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with running_emulator(EmulatorSettings(world=str(TWO_ROOMS)),
                          ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        proc = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--map", str(TWO_ROOMS),
                                      "--goal", "desk", "--no-telemetry", "--quiet",
                                      "--out", str(out)],
                              capture_output=True, text=True, timeout=120)
        true_x, true_y, _ = srv.emu.robot.true_pose
        collisions = srv.emu.robot.collisions
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "route Dock -> desk" in proc.stderr
    assert collisions == 0
    assert math.hypot(true_x - 7000.0, true_y - 3000.0) < 300.0  # by the emulator's truth
    run = json.loads((out / "run.json").read_text())
    assert run["frame"] == "map" and run["start"] == [1000.0, 1000.0, 0.0]
    cycles = [json.loads(line) for line in (out / "cycles.jsonl").read_text().splitlines()]
    # poses in the map frame: the first cycle is at the Dock, the last near the desk
    assert math.hypot(cycles[0]["x_mm"] - 1000.0, cycles[0]["y_mm"] - 1000.0) < 50.0
    wps = [c["waypoint"] for c in cycles]
    n = len(run["route"]["names"])
    assert wps[0] == 0 and wps[-1] == n - 1 and wps == sorted(wps)
    # R2 steers to the active waypoint, and every new waypoint starts a supervisor phase
    points = run["route"]["points"]
    assert all([c["goal_x_mm"], c["goal_y_mm"]] == points[c["waypoint"] + 1] for c in cycles)
    for prev, cur in zip(cycles, cycles[1:], strict=False):
        if cur["waypoint"] != prev["waypoint"]:
            assert cur["phase_changed"] and cur["phase"] > prev["phase"]
            assert "new_phase" in cur["notes"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["odometry_drift_expected_m"] == pytest.approx(
        0.02 * run["route"]["length_mm"] / 1000.0)
    assert metrics["ideal"]["travelled_distance_m"] == pytest.approx(
        run["route"]["length_mm"] / 1000.0)
    assert main(["report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "- route: Dock -> desk" in text and "expected odometry error at the goal" in text
    assert (out / "path.png").stat().st_size > 0


def test_a_first_waypoint_behind_the_robot_is_faced_on_the_spot(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # facing south: the first waypoint is up and to the right, 160 degrees to the left
    with running_emulator(EmulatorSettings(world=str(TWO_ROOMS), pose=(1000.0, 1000.0, -90.0)),
                          ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        proc = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--map", str(TWO_ROOMS),
                                      "--goal", "window", "--start", "1,1,-90",
                                      "--no-telemetry", "--quiet", "--out", str(out)],
                              capture_output=True, text=True, timeout=120)
        true_x, true_y, _ = srv.emu.robot.true_pose
        collisions = srv.emu.robot.collisions
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert collisions == 0 and math.hypot(true_x - 3000.0, true_y - 3000.0) < 300.0
    commands = [json.loads(line) for line in (out / "commands.jsonl").read_text().splitlines()]
    turning = [c for c in commands[:40] if c["vel_mm_s"] == 0 and c["rvel_deg_s"] != 0]
    assert len(turning) >= 10  # about 140 degrees at up to 45 deg/s: a few seconds
    assert all(c["rvel_deg_s"] > 0 for c in turning)  # the short way round (CCW)
    # then the fused controllers drive forward
    assert any(c["vel_mm_s"] > 100 for c in commands[len(turning):])


# A room with a box whose near edge runs 360 mm to the right of the start's axle. Turning on
# the spot, a P2DX's front corners reach 299 mm from the axle and its rear corners 368 mm:
# turned counter-clockwise, the rear swings right into the box; clockwise, only the front
# passes it, 61 mm off (more than the guard's 50 mm margin).
BOX_RIGHT = """2D-Map
MinPos: 0 0
MaxPos: 8000 4000
NumPoints: 0
LineMinPos: 0 0
LineMaxPos: 8000 4000
NumLines: 8
Resolution: 50
Cairn: Goal 2000 2529 0 "" ICON "back"
LINES
0 0 8000 0
8000 0 8000 4000
8000 4000 0 4000
0 4000 0 0
4600 1400 5400 1400
5400 1400 5400 1640
5400 1640 4600 1640
4600 1640 4600 1400
DATA
"""


@pytest.mark.parametrize("guard", [True, False])
def test_a_turn_on_the_spot_whose_rear_would_hit_a_box_goes_the_long_way_round(
        tmp_path: Path, guard: bool) -> None:
    world = tmp_path / "box_right.map"
    world.write_text(BOX_RIGHT, encoding="utf-8")
    config = tmp_path / "config.toml"
    config.write_text(f"[loop]\nturn_guard = {str(guard).lower()}\n", encoding="utf-8")
    out = tmp_path / "run"
    # facing east; the goal is 170 degrees to the left, so the short way round is CCW
    with running_emulator(EmulatorSettings(world=str(world), pose=(5000.0, 2000.0, 0.0)),
                          ServeOptions(lockstep=True, lockstep_timeout_s=0.5)) as srv:
        assert srv.pty_path is not None
        proc = subprocess.run(P2DX + ["run", "--port", srv.pty_path, "--map", str(world),
                                      "--goal", "back", "--start", "5,2,0", "--config",
                                      str(config), "--no-telemetry", "--quiet", "--out",
                                      str(out)],
                              capture_output=True, text=True, timeout=120)
        collisions = srv.emu.robot.collisions
    commands = [json.loads(line) for line in (out / "commands.jsonl").read_text().splitlines()]
    safety = json.loads((out / "metrics.json").read_text())["safety"]
    first_turn = next(c["rvel_deg_s"] for c in commands if c["rvel_deg_s"] != 0)
    if not guard:  # the short way round: the rear corner runs into the box
        assert first_turn > 0 and collisions >= 1 and safety["turn_guards"] == 0
        return
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert collisions == 0
    assert first_turn < 0  # clockwise, the long way round
    assert safety["turn_guards"] >= 1
    assert not any(c["vel_mm_s"] == 0 and c["rvel_deg_s"] > 0 for c in commands[:30])
