"""`p2dx serve --map` takes an initial pose over Zenoh (RViz's 2D Pose Estimate as data): the
published pose follows at once with `pose_source` mcl and a covariance of the spread asked;
without localization, and with a bad value, it is refused with the reason, and the service
goes on."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from p2dx_client import Robot
from p2dx_client.errors import Refused
from tests.support.emulated import wait_for
from tests.support.service import QueryError, served_robot, stop_process

P2DX = [sys.executable, "-m", "fusion_runtime.cli.main"]


def test_an_initial_pose_moves_the_published_pose_there(tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room", serve_args=("--map", "open_room"),
                      subscribe=("state",)) as r:
        with Robot(session=r.session) as robot:
            reply = robot.initial_pose(2.5, 3.0, 45.0, std_xy_m=0.1, std_th_deg=5.0)
        assert reply.ok and reply.x_mm == 2500.0 and reply.y_mm == 3000.0
        states = r.received["state"]

        def there() -> bool:
            s = states[-1] if states else None
            return s is not None and math.hypot(s["x_mm"] - 2500.0, s["y_mm"] - 3000.0) < 200.0

        assert wait_for(there, timeout=10.0, step=0.05), list(states)[-1:]
        last = states[-1]
        assert last["pose_source"] == "mcl" and last["frame"] == "map"
        xx, _, yy, tt = last["pose_cov"]
        # the spread asked: 100 mm and 5 degrees, 1 sigma (the particles' own spread)
        assert 30.0 ** 2 < xx < 200.0 ** 2 and 30.0 ** 2 < yy < 200.0 ** 2
        assert math.radians(2.0) ** 2 < tt < math.radians(10.0) ** 2
        # out of range: refused before the loop sees it, the service carries on
        with pytest.raises(QueryError):
            r.query("initial_pose", {"x": 2.5, "y": 3.0, "th": 0.0, "std_xy_m": -1.0})
        assert r.query("status", {})["link"] == "connected"
        code, _, err = stop_process(r.serve)
        assert code == 0, err
    assert "initial pose (2.500, 3.000, 45.0) +- 100 mm, 5.0 deg" in err


def test_without_localization_an_initial_pose_is_refused_with_the_reason(
        tmp_path: Path) -> None:
    with served_robot(tmp_path, "open_room",
                      serve_args=("--map", "open_room", "--localization", "off")) as r:
        with Robot(session=r.session) as robot, pytest.raises(Refused, match="localization is off"):
            robot.initial_pose(1.0, 1.0, 0.0)
        assert r.query("status", {})["link"] == "connected"
        # the command line says the same
        out = subprocess.run(P2DX + ["initial-pose", "1,1,0", "--connect",
                                     f"tcp/127.0.0.1:{r.zenoh_port}"],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 1 and "refused: localization is off" in out.stderr
        assert "Traceback" not in out.stderr
