"""Three robots, three `p2dx serve`s, one client session on all three: each gets its own goal
and its own result. Real processes on ptys and loopback."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from tests.support.emulated import free_port, wait_for
from tests.support.service import start_serve, start_sim, stop_process

ROBOTS = ("r1", "r2", "r3")
GOALS = {"r1": (1.0, 0.0), "r2": (0.8, 0.5), "r3": (1.0, -0.4)}


def _fleet_session(ports: list[int], timeout_s: float = 30.0) -> zenoh.Session:
    """One session connected to the three services. Peer mode: a Zenoh *client* opens one
    session to the first endpoint it reaches (the others are fallbacks), so in client mode
    only one of the three robots answers."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("connect/endpoints",
                     json.dumps([f"tcp/127.0.0.1:{p}" for p in ports]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(cfg)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _query(session: zenoh.Session, key: str, body: dict[str, Any], timeout_s: float = 5.0
           ) -> dict[str, Any] | None:
    for reply in session.get(key, payload=json.dumps(body).encode(), timeout=timeout_s):
        if reply.ok is not None:
            return dict(json.loads(reply.ok.payload.to_bytes()))
    return None


def test_one_session_drives_three_robots(tmp_path: Path) -> None:
    sims, serves = [], []
    ports = {name: free_port() for name in ROBOTS}
    results: list[dict[str, Any]] = []
    lock = threading.Lock()
    session = None
    subs = []
    try:
        for name in ROBOTS:
            sim, link, _ = start_sim(tmp_path, "open_room", ("--speed", "4"), name=f"sim-{name}")
            sims.append(sim)
            serves.append(start_serve(link, ports[name], tmp_path / f"runs-{name}", name))
        session = _fleet_session(list(ports.values()))

        def take(sample: zenoh.Sample) -> None:
            with lock:
                results.append(json.loads(sample.payload.to_bytes()))

        subs.append(session.declare_subscriber("p2dx/*/nav/result", take))

        def all_connected() -> bool:
            for name in ROBOTS:
                st = _query(session, f"p2dx/{name}/status", {}, timeout_s=2.0)
                if st is None or st["link"] != "connected" or st["robot"] != name:
                    return False
            return True

        assert wait_for(all_connected, timeout=30.0, step=0.2), "not all three connected"
        ids = {}
        for name in ROBOTS:
            x, y = GOALS[name]
            reply = _query(session, f"p2dx/{name}/nav/goal", {"x": x, "y": y})
            assert reply is not None and reply["accepted"], (name, reply)
            assert reply["robot"] == name
            ids[name] = reply["goal_id"]
        assert len(set(ids.values())) == 3

        def all_done() -> bool:
            with lock:
                return {r["goal_id"] for r in results} >= set(ids.values())

        assert wait_for(all_done, timeout=60.0, step=0.1), results
        time.sleep(0.5)
        with lock:
            got = list(results)
        assert len(got) == 3, got
        by_robot = {r["robot"]: r for r in got}
        assert set(by_robot) == set(ROBOTS)
        for name in ROBOTS:
            res = by_robot[name]
            assert res["goal_id"] == ids[name]
            assert res["outcome"] == "goal", res
            x, y = GOALS[name]
            assert math.hypot(res["x_mm"] - x * 1000.0, res["y_mm"] - y * 1000.0) < 250.0, res
    finally:
        for sub in subs:
            sub.undeclare()
        if session is not None:
            session.close()
        for proc in serves + sims:
            stop_process(proc)
