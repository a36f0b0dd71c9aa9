"""AMRISim with our office map: it loads the file, places the two boxes where we do (its sonar
agrees with ours in front of them), and ``p2dx run --port socket://...`` reaches the office
goal there. The true pose comes from AMRISim's SIMSTAT (SIM_STAT 237 -> packet 0x62)."""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from p2dx_bridge.params import params_for
from p2dx_maps.worlds import WORLDS, load_world
from sim_device.sonar import SonarArray
from tests.support.interop import ArcosTcp, amrisim

MODEL = "p3dx-nolaser"
# (x mm, y mm, th deg) looking at the boxes: box1 (3200, 600) and box2 (10000, -600),
# 0.4 x 0.4 m, from the front, the side and behind.
BOX_POSES = [(2200, 600, 0), (3200, -350, 90), (4300, 600, 180), (9000, -600, 0),
             (10000, 300, -90), (11000, -600, 180)]


def _report(record: dict) -> None:  # type: ignore[type-arg]
    out = os.environ.get("P2DX_INTEROP_REPORT")
    if out:
        with Path(out).open("a") as fh:
            fh.write(json.dumps(record) + "\n")


def test_amrisim_loads_the_office_with_our_boxes(tmp_path: Path) -> None:
    office = Path(WORLDS["office"])
    log = tmp_path / "amrisim.log"
    rows = []
    with amrisim(office, MODEL, log) as port:
        client = ArcosTcp(port)
        try:
            subclass = client.connect()[1:].split(b"\0")[2].decode()
            for x, y, th in BOX_POSES:
                client.set_pose(x, y, th)
                client.packets(0.6)
                raw = client.latest_sonar(0.8)
                true = client.sim_stat()
                rows.append(((true.x_mm, true.y_mm, true.th_deg), raw))
        finally:
            client.close()
    text = log.read_text(errors="replace")
    assert text.count("Found a Box Obstacle") == 2, text[-3000:]
    p = params_for(subclass)
    sonar = SonarArray([(s.x_mm, s.y_mm, s.th_deg) for s in p.sonar_poses], model="single")
    world = load_world("office")
    ok = n = 0
    worst = 0.0
    for (x, y, th), raw in rows:
        ours = sonar.measure(range(16), (x, y, math.radians(th)), world)
        for disc in (3, 4):  # the two front discs look straight at the box
            theirs = raw[disc] * p.range_conv
            assert abs(ours[disc] - theirs) <= 60.0, ((x, y, th), disc, ours[disc], theirs)
            assert theirs < 1100.0  # AMRISim sees the box, not the wall behind it
        for disc in range(16):
            theirs = raw[disc] * p.range_conv
            n += 1
            ok += abs(ours[disc] - theirs) <= max(150.0, 0.15 * theirs)
            worst = max(worst, abs(ours[disc] - theirs))
    print(f"\noffice in AMRISim: {ok}/{n} readings agree at {len(rows)} poses by the boxes")
    _report({"test": "office_boxes", "agree": ok, "n": n})
    assert ok >= 0.9 * n


@pytest.mark.parametrize("localized", [False, True], ids=["odometry", "localized"])
def test_p2dx_run_reaches_the_office_goal_in_amrisim(tmp_path: Path, localized: bool) -> None:
    """The office goal from the start, by odometry (the goal in the odometry frame) and on the
    office map with localization on, with AMRISim's own odometry error (SIMSTAT says it is
    on: its robot models' default 0.0075 m/m, rad/rad)."""
    office = Path(WORLDS["office"])
    goal = load_world("office").goal
    assert goal is not None
    out = tmp_path / "run"
    where = (["--map", str(office), "--start", "0,0,0"] if localized else [])
    with amrisim(office, MODEL, tmp_path / "amrisim.log") as port:
        # AMRISim reads the start heading as radians; put the robot on the start exactly.
        client = ArcosTcp(port)
        client.connect()
        client.set_pose(0, 0, 0)
        client.packets(0.5)
        start = client.sim_stat()
        client.close()
        time.sleep(1.0)
        t0 = time.monotonic()
        run = subprocess.run(
            [sys.executable, "-m", "fusion_runtime.cli", "run", "--port",
             f"socket://127.0.0.1:{port}", "--goal", f"{goal[0] / 1000},{goal[1] / 1000}",
             *where, "--no-telemetry", "--quiet", "--out", str(out)],
            capture_output=True, text=True, timeout=600)
        wall = time.monotonic() - t0
        time.sleep(1.0)
        client = ArcosTcp(port)
        client.connect()
        true = client.sim_stat()
        client.close()
    assert math.hypot(start.x_mm, start.y_mm) < 2.0
    assert true.odometry_error, "AMRISim reports no odometry error for its model"
    err = math.hypot(true.x_mm - goal[0], true.y_mm - goal[1])
    states = [json.loads(line) for line in (out / "states.jsonl").read_text().splitlines()]
    stalls = sum(bool(s["stall_left"] or s["stall_right"]) for s in states)
    print(f"\np2dx run in AMRISim ({'localized' if localized else 'odometry'}): "
          f"{run.stdout.strip().splitlines()[-1] if run.stdout else ''}; "
          f"true final pose ({true.x_mm:.0f}, {true.y_mm:.0f}, {true.th_deg:.0f}), error "
          f"{err / 1000:.3f} m, AMRISim odometry error {true.odometry_error_xyth}, "
          f"SIPs with stall {stalls}, wall {wall:.0f} s")
    _report({"test": "amrisim_mission", "localized": localized, "returncode": run.returncode,
             "true_error_m": err / 1000, "stall_sips": stalls, "wall_s": wall,
             "stdout": run.stdout[-500:]})
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert {s["pose_source"] for s in states} == {"mcl" if localized else "odometry"}
    assert err <= 200.0
    assert stalls == 0


def _final_pose(stdout: str) -> tuple[float, float, float]:
    """The last ``Pose=(x,y,th)`` simpleMotionCommands printed (mm, mm, deg)."""
    import re

    found = re.findall(r"Pose=\((-?[\d.]+),(-?[\d.]+),(-?[\d.]+)\)", stdout)
    assert found, stdout[-2000:]
    x, y, th = found[-1]
    return float(x), float(y), float(th)


def test_simple_motion_commands_ends_where_amrisim_does(tmp_path: Path) -> None:
    """ARIA's motion script on the same map: AMRISim's p3dx-no-error against our p3dx."""
    from sim_device.emulator import EmulatorSettings
    from sim_device.serve import ServeOptions
    from tests.support.emulated import running_emulator
    from tests.support.interop import aria_dir, aria_env, free_port

    example = str(aria_dir() / "examples" / "simpleMotionCommands")
    office = Path(WORLDS["office"])
    with amrisim(office, "p3dx-no-error", tmp_path / "amrisim.log") as port:
        client = ArcosTcp(port)
        client.connect()
        client.set_pose(0, 0, 0)
        client.packets(0.5)
        client.close()
        time.sleep(1.0)
        theirs = subprocess.run([example, "-rh", "127.0.0.1", "-rrtp", str(port)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=aria_env(), timeout=120)
    port = free_port()
    with running_emulator(EmulatorSettings(world="office", model="p3dx"),
                          ServeOptions(pty=False, tcp=("127.0.0.1", port))):
        ours = subprocess.run([example, "-rh", "127.0.0.1", "-rrtp", str(port)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env=aria_env(), timeout=120)
    a, b = _final_pose(theirs.stdout), _final_pose(ours.stdout)
    dist = math.hypot(a[0] - b[0], a[1] - b[1])
    dth = abs((a[2] - b[2] + 180) % 360 - 180)
    print(f"\nsimpleMotionCommands end: AMRISim {a}, ours {b}: {dist:.1f} mm, {dth:.2f} deg apart")
    _report({"test": "motion", "amrisim": a, "ours": b, "dist_mm": dist, "dth_deg": dth})
    assert dist <= 60.0 and dth <= 4.0
