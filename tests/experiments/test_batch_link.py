"""The batch link against the pty: the same mission, byte for byte, for the same seed; and the
same Table 3 on every path a user can take (pty lockstep, batch, with lost SIPs)."""

from __future__ import annotations

import io
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from fusion_runtime.config import Config
from fusion_runtime.experiments.office import DemoOptions, run_office_mission
from fusion_runtime.mission import MissionOptions, run_mission
from p2dx_bridge.driver import Driver, DriverSettings
from sim_device.batch import BatchLink
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.faults import FaultSettings
from sim_device.serve import ServeOptions
from tests.support.emulated import running_emulator

_GOAL = (3000.0, 1500.0)  # mm, in the open room


def _cfg(hold_after_s: float = 0.35) -> Config:
    cfg = Config()
    return cfg.model_copy(update={
        "telemetry": cfg.telemetry.model_copy(update={"enabled": False}),
        "loop": cfg.loop.model_copy(update={"stale_after_s": hold_after_s})})


def _settings() -> EmulatorSettings:
    # noise on both sonar and odometry: every seeded draw has to line up for the bytes to match
    return EmulatorSettings(world="open_room", seed=11, sonar_noise_mm=15.0, odometry_error=0.02)


# The loop's hold when no SIP came for loop.stale_after_s is a wall-clock safety net: on a
# loaded machine the emulator thread can be starved that long and the hold adds a VEL 0 the
# batch run never sends. The byte comparison is about the bytes, so the net is widened there.
_HOLD_WIDE = _cfg(hold_after_s=5.0)


def _patient(st: DriverSettings) -> DriverSettings:
    """The connect's re-sends are wall-clock nets as well: OPEN + CONFIG + PULSE again after
    0.2 s without a SIP, CONFIG + PULSE again after 0.2 s without a CONFIG, a new try after 1 s.
    On a loaded machine a starved emulator thread earns a re-send on the pty that the batch run
    never makes, and in lockstep its PULSE is one more cycle (one CI run in three failed so).
    Widened here for the same reason as the hold."""
    return replace(st, config_resend_s=2.0, config_window_s=5.0, open_timeout_s=5.0)


def _run(path: str) -> dict[str, Any]:
    """One mission over ``path`` ("pty" | "batch"): bytes each way after the first OPEN, truth
    rows and the mission's metrics."""
    truth = io.StringIO()
    emu = Emulator(_settings(), truth=truth)
    host_bytes = bytearray()
    robot_bytes = bytearray()

    def attach(session: Any) -> None:
        def seen_in(data: bytes) -> None:
            if emu.device.is_open or host_bytes:
                host_bytes.extend(data)

        session.on_bytes_in = seen_in
        session.on_bytes_out = lambda data: robot_bytes.extend(data) if emu.device.is_open else None

    if path == "batch":
        link = BatchLink(emu, "open_room")
        attach(link.session)

        def make(url: str, st: DriverSettings) -> Driver:
            return Driver(url, _patient(st), clock=link.clock, link_factory=link.open,
                          sleep=link.sleep)

        out = run_mission(MissionOptions(port=link.url, goal_mm=_GOAL, cfg=_HOLD_WIDE, make_driver=make))
    else:
        with running_emulator(settings=None, options=ServeOptions(lockstep=True, lockstep_timeout_s=2.0),
                              emulator=emu) as srv:
            attach(srv.session)
            out = run_mission(MissionOptions(
                port=str(srv.pty_path), goal_mm=_GOAL, cfg=_HOLD_WIDE,
                make_driver=lambda url, st: Driver(url, _patient(st))))
    rows = [json.loads(line) for line in truth.getvalue().splitlines()]
    # truth times count from the emulator's start; before the first OPEN it idles on the wall
    # clock on a pty, so compare them from the first row (the first SIP of the session)
    t0 = rows[0]["t"] if rows else 0.0
    for row in rows:
        row["t"] = round(row["t"] - t0, 6)
    return {"host": bytes(host_bytes), "robot": bytes(robot_bytes), "truth": rows,
            "metrics": out.metrics, "outcome": out.result.outcome}


def _mission_part(data: bytes) -> bytes:
    """The bytes up to the driver's closing VEL 0 / ENABLE 0 / CLOSE: how a run ends on a pty
    depends on when the host lets go of it, not on the mission."""
    close = bytes.fromhex("FA FB 06 04 3B 00 00 04 3B")  # ENABLE 0 (ARCOS.md §3)
    cut = data.rfind(close)
    return data[:cut] if cut >= 0 else data


def test_batch_and_pty_give_the_same_mission_byte_for_byte() -> None:
    pty = _run("pty")
    batch = _run("batch")
    assert pty["outcome"] == batch["outcome"] == "goal"
    assert len(pty["host"]) > 100 * 18  # over a hundred cycles of VEL + RVEL (18 bytes each)
    assert _mission_part(pty["host"]) == _mission_part(batch["host"])
    n = min(len(pty["truth"]), len(batch["truth"]))
    assert n > 50
    assert pty["truth"][: n - 1] == batch["truth"][: n - 1]
    # the SIP stream the host decoded: equal up to the last cycle before closing
    k = min(len(pty["robot"]), len(batch["robot"])) - 200
    assert pty["robot"][:k] == batch["robot"][:k]


def _table(m: dict[str, Any]) -> tuple[float, ...]:
    return (m["safety_mm"], m["average_velocity_mm_s"], m["travelled_distance_m"], m["elapsed_time_s"])


@pytest.mark.parametrize("drop", [0.0, 0.2])
def test_table3_is_the_same_on_the_pty_and_the_batch_path_and_matches_truth(
        tmp_path: Path, drop: float) -> None:
    """Lost SIPs do not shrink mission time: it follows the emulator's clock (uC TIME)."""
    common = {"world": "open_room", "goal": _GOAL, "seed": 3, "cfg": _cfg(), "quiet": True,
              "faults": FaultSettings(drop_rate=drop)}
    results = {link: run_office_mission(DemoOptions(**common, link=link, out_dir=tmp_path / link)).metrics
               for link in ("pty", "batch")}
    for m in results.values():
        assert m["outcome"] == "goal" and m["collisions"] == 0
        assert m["clock"]["mode"] == "robot"
        # mission time against the emulator's own, whose truth rows also cover the connect
        # (a few SIP cycles from OPEN to the first cycle of the loop): at most 0.5 s apart
        assert 0.0 <= m["truth"]["elapsed_time_s"] - m["elapsed_time_s"] <= 0.5
        assert m["average_velocity_mm_s"] <= Config().metrics.v_max_mm_s + 1.0
    # equal on a quiet machine; a starved emulator thread may trigger the pty run's wall-clock
    # hold (see _HOLD_WIDE), which moves a figure by a fraction of a per cent
    for a, b in zip(_table(results["pty"]), _table(results["batch"]), strict=True):
        assert math.isclose(a, b, rel_tol=0.03)


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_table3_in_real_time_and_sped_up_matches_the_batch_path(tmp_path: Path, speed: float) -> None:
    """On the wall clock the command lands a physics step or two after its SIP rather than on
    the cycle boundary, so the figures agree within a few per cent, not exactly."""
    common = {"world": "open_room", "goal": _GOAL, "seed": 3, "cfg": _cfg(), "quiet": True}
    batch = run_office_mission(DemoOptions(**common, link="batch", out_dir=tmp_path / "b")).metrics
    timed = run_office_mission(DemoOptions(**common, realtime=True, speed=speed,
                                           out_dir=tmp_path / "rt")).metrics
    assert timed["outcome"] == batch["outcome"] == "goal"
    assert timed["clock"]["mode"] == "robot" and timed["collisions"] == 0
    for a, b in zip(_table(timed), _table(batch), strict=True):
        assert math.isclose(a, b, rel_tol=0.05), (_table(timed), _table(batch))
