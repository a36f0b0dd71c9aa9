"""Map missions in AMRISim: from the Dock of AMRISim's own AMROffice.map, ``p2dx run --map``
(localizing on the map, its default) reaches room1, room2, room4 and Outside with no stall,
within 0.2 m of the goal by AMRISim's true pose (SIMSTAT). The map is the one shipped with the
AMRISim build ($AMRISIM).

The odometry error is AMRISim's own: its robot models' default ``odom_error [0.0075 0.0075
0.0075]`` (m per m, m per m, rad per rad; PioneerRobotModels.world.inc), drawn anew at each
update in the interactive build. The test reads it back from SIMSTAT and requires it on."""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from p2dx_maps.map_format import load_map
from tests.support.interop import ArcosTcp, amrisim, amrisim_dir

MODEL = "p3dx-nolaser"
GOALS = ("room1", "room2", "room4", "Outside")


# AMRISim runs in real time: a mission takes minutes, and the run's own 900 s limit is the one
# that should end it, not pytest-timeout's default 120 s.
@pytest.mark.timeout(960)
@pytest.mark.parametrize("goal", GOALS)
def test_p2dx_run_map_reaches_the_named_goal_from_the_dock(goal: str, tmp_path: Path) -> None:
    office = amrisim_dir() / "AMROffice.map"
    if not office.is_file():
        pytest.skip(f"{office} is not in the AMRISim build")
    world = load_map(office)
    dock = next(p for p in world.places if p.kind == "Dock")
    target = next(p for p in world.places if p.name == goal)
    out = tmp_path / "run"
    with amrisim(office, MODEL, tmp_path / "amrisim.log") as port:
        client = ArcosTcp(port)
        client.connect()
        client.set_pose(dock.x_mm, dock.y_mm, dock.th_deg)
        client.packets(0.5)
        start = client.sim_stat()
        client.close()
        time.sleep(1.0)
        run = subprocess.run(
            [sys.executable, "-m", "fusion_runtime.cli", "run", "--port",
             f"socket://127.0.0.1:{port}", "--map", str(office), "--goal", goal,
             "--no-telemetry", "--quiet", "--out", str(out)],
            capture_output=True, text=True, timeout=900)
        time.sleep(1.0)
        client = ArcosTcp(port)
        client.connect()
        true = client.sim_stat()
        client.close()
    assert math.hypot(start.x_mm - dock.x_mm, start.y_mm - dock.y_mm) < 5.0
    assert true.odometry_error, "AMRISim reports no odometry error for its model"
    err = math.hypot(true.x_mm - target.x_mm, true.y_mm - target.y_mm)
    states = [json.loads(line) for line in (out / "states.jsonl").read_text().splitlines()]
    stalls = sum(bool(s["stall_left"] or s["stall_right"]) for s in states)
    last = states[-1]
    drift = math.hypot(last["odom_x_mm"] - true.x_mm, last["odom_y_mm"] - true.y_mm)
    print(f"\nAMRISim, Dock -> {goal}: {run.stdout.strip().splitlines()[-1] if run.stdout else ''}"
          f"; true error {err / 1000:.3f} m, dead reckoning off by {drift / 1000:.3f} m, "
          f"AMRISim odometry error {true.odometry_error_xyth}, SIPs with stall {stalls}")
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert {s["pose_source"] for s in states} == {"mcl"}
    assert err <= 200.0
    assert stalls == 0
