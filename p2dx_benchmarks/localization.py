"""Localization on AMROffice.map by the emulator's truth: the chained tour as one service
session, a kidnap in the middle of it, and global localization. Figures only; nothing here
passes or fails.

    python -m p2dx_benchmarks.localization --seeds 20                   # the tour, mcl and off
    python -m p2dx_benchmarks.localization --seeds 20 --kidnap-m 2      # kidnapped mid-tour
    python -m p2dx_benchmarks.localization --seeds 20 --global          # from a uniform spread

One session is :class:`~fusion_runtime.service.service.RobotService` (what ``p2dx serve``
runs) on the batch link to an emulated p3dx in lockstep, given the tour's goals one after
another as a client would, each when the last one's result came. The emulator runs with
``--odometry-bias 1.01,0.99,1.02 --odometry-error 0.01 --sonar-noise 20`` and the seed's draws.
At every SIP the pose the service publishes is held against the emulator's true pose.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TOUR", "TourRun", "run_tour", "main"]

#: the chained tour of AMROffice.map, from the Dock and back (about 100 m)
TOUR = ("room1", "room2", "Outside", "Far Away", "room4", "Dock")
BIAS = (1.01, 0.99, 1.02)
ODOMETRY_ERROR = 0.01
SONAR_NOISE_MM = 20.0
#: the localized pose is back when its error stays within this (mm) for RECOVERED_SIPS SIPs
RECOVERED_MM = 300.0
RECOVERED_SIPS = 20


@dataclass(slots=True)
class TourRun:
    """One session: how each goal ended, by truth, and the pose error over the whole tour."""

    seed: int
    localization: str
    outcomes: list[str]
    goal_errors_mm: list[float]  # true distance from each goal at its result (mm)
    error_p50_mm: float
    error_p95_mm: float
    error_max_mm: float
    travelled_m: float
    sim_s: float
    wall_s: float
    collisions: int
    update_ms_p99: float = math.nan
    update_ms_max: float = math.nan
    # kidnap / global: metres driven from the kidnap (or the start) until the error stayed
    # within RECOVERED_MM; nan when it never did
    recovered_after_m: float = math.nan
    errors_mm: list[float] = field(default_factory=list, repr=False)


class _TourSource:
    """The client: the next goal once the last one's result came (and the motors are on)."""

    def __init__(self, goals: Sequence[str]) -> None:
        from fusion_runtime.records import NavGoalRequest, Reply

        self._make = lambda name: NavGoalRequest(None, None, None, name, Reply())
        self.goals = list(goals)
        self.waiting = False
        self.rejected_total = 0
        self.refusals: list[str] = []
        self.ready = False
        self._last: Any = None

    def poll(self) -> list[Any]:
        if self.waiting or not self.goals or not self.ready:
            return []
        self.waiting = True
        req = self._make(self.goals.pop(0))
        self._last = req
        return [req]

    def check_reply(self) -> None:
        """A refused goal frees the client to send the next."""
        reply = self._last
        if reply is not None and reply.reply.done:
            value = reply.reply.wait(0.0) or {}
            if not value.get("accepted", False):
                self.refusals.append(str(value.get("reason")))
                self.waiting = False
            self._last = None


class _Watch:
    """Listener of the service: truth against the published pose at every state sample, the
    results, and the kidnap when it falls due."""

    def __init__(self, emu: Any, source: _TourSource, kidnap_m: float, kidnap_at_s: float,
                 seed: int) -> None:
        self.emu = emu
        self.source = source
        self.service: Any = None  # the service it listens to, set once that is built
        self.errors: list[float] = []
        self.travel: list[float] = []
        self.results: list[Any] = []
        self.goal_errors: list[float] = []
        self._last_true: tuple[float, float] | None = None
        self._travelled = 0.0
        self.kidnap_m = kidnap_m
        self.kidnap_at_s = kidnap_at_s
        self.kidnap_index: int | None = None
        self._rng = np.random.default_rng(10_000 + seed)

    def on_state(self, s: Any) -> None:
        x, y, th = self.emu.robot.true_pose
        if self._last_true is not None:
            self._travelled += math.hypot(x - self._last_true[0], y - self._last_true[1])
        self._last_true = (x, y)
        self.errors.append(math.hypot(s.x_mm - x, s.y_mm - y))
        self.travel.append(self._travelled)
        st = self.service.driver.state
        if st is not None and st.motors_enabled and st.sips > 5:
            self.source.ready = True
        self.source.check_reply()
        if (self.kidnap_m > 0 and self.kidnap_index is None
                and self.emu.t >= self.kidnap_at_s):
            self._kidnap(x, y, th)

    def _kidnap(self, x: float, y: float, th: float) -> None:
        """Put the body kidnap_m away, on free floor at least half a metre from any line."""
        world = self.emu.world
        for _ in range(500):
            a = self._rng.uniform(-math.pi, math.pi)
            nx, ny = x + self.kidnap_m * 1000 * math.cos(a), y + self.kidnap_m * 1000 * math.sin(a)
            if not world.collides_circle(nx, ny, 500.0):
                self.emu.kidnap((nx, ny, th))
                self._last_true = (nx, ny)
                self.kidnap_index = len(self.errors)
                return

    def on_nav_result(self, r: Any) -> None:
        x, y, _ = self.emu.robot.true_pose
        goal = r.goal
        self.goal_errors.append(math.hypot(goal["x_mm"] - x, goal["y_mm"] - y))
        self.results.append(r)
        self.source.waiting = False
        if not self.source.goals:
            self.service.stop()

    def recovered_after_m(self, start: int) -> float:
        """Metres driven from sample ``start`` until the error stayed within RECOVERED_MM."""
        e = self.errors
        run = 0
        for k in range(start, len(e)):
            run = run + 1 if e[k] <= RECOVERED_MM else 0
            if run >= RECOVERED_SIPS:
                first = k - RECOVERED_SIPS + 1
                return (self.travel[first] - self.travel[start]) / 1000.0
        return math.nan


def run_tour(map_path: Path, seed: int, localization: str = "mcl", kidnap_m: float = 0.0,
             kidnap_at_s: float = 120.0, global_start: bool = False,
             goals: Sequence[str] = TOUR, max_sim_s: float = 1500.0,
             runs_dir: Path | None = None) -> TourRun:
    """One service session driving ``goals`` in turn from the map's Dock (see the module);
    ``runs_dir``: the service's run folders (one per goal) and its truth go there."""
    from fusion_runtime.config import Config
    from fusion_runtime.localization import localizer_factory
    from fusion_runtime.map_mission import load_map_world, place_pose
    from fusion_runtime.service.service import RobotService
    from p2dx_bridge.driver import Driver, DriverSettings
    from sim_device.batch import BatchLink
    from sim_device.emulator import Emulator, EmulatorSettings, open_truth

    cfg = Config()
    cfg = cfg.model_copy(update={
        "telemetry": cfg.telemetry.model_copy(update={"enabled": False}),
        "robot": cfg.robot.model_copy(update={"subtype": "p3dx"})})
    world = load_map_world(map_path)
    if runs_dir is not None:
        runs_dir.mkdir(parents=True, exist_ok=True)
    start, _ = place_pose(world, None)
    emu = Emulator(EmulatorSettings(world=str(map_path),
                                    pose=(start[0], start[1], math.degrees(start[2])),
                                    model="p3dx", seed=seed, sonar_noise_mm=SONAR_NOISE_MM,
                                    odometry_error=ODOMETRY_ERROR, odometry_bias=BIAS),
                   truth=open_truth(str(runs_dir / "truth.jsonl") if runs_dir else None))
    link = BatchLink(emu, "tour")

    def make(url: str, st: DriverSettings) -> Driver:
        return Driver(url, st, clock=link.clock, link_factory=link.open, sleep=link.sleep)

    make_localizer = localizer_factory(world, cfg.localization.model_copy(update={"seed": seed}),
                                       None if global_start else start)

    source = _TourSource(goals)
    watch = _Watch(emu, source, kidnap_m, kidnap_at_s, seed)
    service = RobotService(link.url, cfg, world=world, map_path=Path(map_path), start=start,
                           runs_dir=runs_dir, listeners=[watch], sources=[source],
                           make_driver=make,
                           make_localizer=make_localizer if localization == "mcl" else None,
                           log=lambda line: None, host_clock=link.clock, sleep=link.sleep)
    watch.service = service
    t0 = time.perf_counter()

    def stop_at_limit(mode: str, compute_s: float) -> None:
        if emu.t > max_sim_s:
            service.stop()

    service.on_compute = stop_at_limit
    service.run()
    emu.close_truth()
    wall = time.perf_counter() - t0
    e = np.array(watch.errors) if watch.errors else np.array([math.nan])
    stats = service.localizer.stats() if service.localizer is not None else {}
    outcomes = [r.outcome for r in watch.results] + ["refused: " + r for r in source.refusals]
    outcomes += ["not sent"] * len(source.goals)
    if kidnap_m > 0:
        recovered = (watch.recovered_after_m(watch.kidnap_index)
                     if watch.kidnap_index is not None else math.nan)
    elif global_start:
        recovered = watch.recovered_after_m(0)
    else:
        recovered = math.nan
    return TourRun(seed, localization, outcomes, watch.goal_errors,
                   float(np.percentile(e, 50)), float(np.percentile(e, 95)), float(e.max()),
                   watch._travelled / 1000.0, emu.t, wall, int(emu.robot.collisions),  # noqa: SLF001
                   float(stats.get("update_ms_p99", math.nan)),
                   float(stats.get("update_ms_max", math.nan)), recovered,
                   [float(v) for v in e])


def _line(r: TourRun) -> str:
    goals = " ".join(f"{o[:4]}:{g / 1000:.2f}" for o, g in zip(r.outcomes, r.goal_errors_mm,
                                                              strict=False))
    extra = (f" recovered after {r.recovered_after_m:.1f} m" if not math.isnan(r.recovered_after_m)
             else "")
    return (f"seed {r.seed:2d} {r.localization:4s} error p50 {r.error_p50_mm:5.0f} p95 "
            f"{r.error_p95_mm:5.0f} max {r.error_max_mm:5.0f} mm; {r.travelled_m:5.1f} m in "
            f"{r.sim_s:5.0f} s sim, {r.wall_s:4.1f} s wall; collisions {r.collisions}; update "
            f"p99 {r.update_ms_p99:.1f} ms; goals {goals}{extra}")


def _spread(values: Sequence[float]) -> str:
    v = [x for x in values if not math.isnan(x)]
    if not v:
        return "n 0"
    return f"n {len(v)}, median {statistics.median(v):.3g}, range {min(v):.3g}..{max(v):.3g}"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.localization",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--map", type=Path, default=None,
                   help="AMROffice.map (default $P2DX_AMROFFICE_MAP, or $AMRISIM/AMROffice.map)")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--localization", choices=("mcl", "off", "both"), default="both")
    p.add_argument("--kidnap-m", type=float, default=0.0, help="kidnap this far mid-tour")
    p.add_argument("--kidnap-at", type=float, default=120.0, metavar="S",
                   help="simulated s after the start")
    p.add_argument("--global", dest="global_start", action="store_true",
                   help="start from a uniform spread over the free space")
    p.add_argument("--json", type=Path, help="write every run here")
    args = p.parse_args(argv)
    from p2dx_benchmarks.emulator_bench import amroffice_map

    map_path = args.map or amroffice_map() or Path("AMROffice.map")
    if not map_path.is_file():
        print(f"no map at {map_path}: give --map or set P2DX_AMROFFICE_MAP", file=sys.stderr)
        return 2
    modes = ["mcl", "off"] if args.localization == "both" else [args.localization]
    if args.kidnap_m > 0 or args.global_start:
        modes = ["mcl"]
    runs: list[TourRun] = []
    for mode in modes:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = run_tour(map_path, seed, mode, args.kidnap_m, args.kidnap_at, args.global_start)
            runs.append(r)
            print(_line(r), flush=True)
    for mode in modes:
        rs = [r for r in runs if r.localization == mode]
        reached = sum(o == "goal" for r in rs for o in r.outcomes)
        within = sum(g <= 300.0 for r in rs for g in r.goal_errors_mm)
        total = sum(len(r.outcomes) for r in rs)
        print(f"{mode}: {len(rs)} tours; goals reached {reached}/{total}, within 0.30 m by truth "
              f"{within}/{total}; collisions {sum(r.collisions for r in rs)}")
        print(f"  error p95 (mm): {_spread([r.error_p95_mm for r in rs])}")
        print(f"  error max (mm): {_spread([r.error_max_mm for r in rs])}")
        print(f"  tour length (m): {_spread([r.travelled_m for r in rs])}")
        if mode == "mcl":
            print(f"  update p99 (ms): {_spread([r.update_ms_p99 for r in rs])}")
        if args.kidnap_m > 0 or args.global_start:
            rec = [r.recovered_after_m for r in rs]
            ok = sum(not math.isnan(v) and v <= (10.0 if args.kidnap_m > 0 else 15.0) for v in rec)
            print(f"  recovered within {'10' if args.kidnap_m > 0 else '15'} m: {ok}/{len(rs)}; "
                  f"metres: {', '.join('never' if math.isnan(v) else f'{v:.1f}' for v in rec)}")
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) | {"errors_mm": None} for r in runs]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
