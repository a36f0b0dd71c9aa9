"""The paper's office experiment: the emulator on a real pty, the runtime through the driver
exactly as `p2dx run`, ground truth from the emulator, Table 3 and a run folder.

Experiments are the only runtime code that imports the emulator (``sim_device``).
"""

from __future__ import annotations

import io
import json
import math
import shutil
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from fusion_runtime.config import Config
from fusion_runtime.experiments.foxglove_view import emulated_view
from fusion_runtime.mission import MissionOptions, run_mission
from fusion_runtime.records import CycleRecord
from fusion_runtime.report.document import write_report
from fusion_runtime.report.jsonl import read_jsonl
from fusion_runtime.report.metrics import ideal_metrics
from fusion_runtime.report.run_folder import truth_metrics, write_metrics
from p2dx_bridge.driver import Driver, DriverSettings
from p2dx_maps.route import NoRouteError, Route, ideal_route, route_smoothness_deg
from p2dx_maps.world import World
from p2dx_maps.worlds import WORLDS, load_world
from sim_device.batch import BatchLink
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.faults import FaultSettings
from sim_device.process import EmulatorProcess
from sim_device.serve import ServeOptions, Server

__all__ = ["DemoOptions", "DemoResult", "ScenarioError", "run_office_mission", "route_for"]


class ScenarioError(ValueError):
    """An experiment that cannot be set up (unknown world, no route, bad start); names the option."""


@dataclass(slots=True)
class DemoOptions:
    """What `p2dx demo` was asked for."""

    world: str = "office"
    start: str | None = None
    goal: tuple[float, float] | None = None  # mm
    seed: int = 0
    cfg: Config | None = None
    out_dir: Path = Path("runs/demo")
    realtime: bool = False
    speed: float = 1.0  # with realtime: the emulator runs this many times faster than the wall clock
    record: Path | None = None
    scenario: str = "office"
    quiet: bool = False
    corrupt: float = 0.0
    drop: float = 0.0
    faults: FaultSettings | None = None  # overrides corrupt/drop when given
    sonar_model: str = "single"  # emulator sonar projection: single | closest
    sonar_noise_mm: float = 0.0  # emulator sonar noise std, mm
    sonar_throwaway_prob: float = 0.0  # closest only: dropout probability
    foxglove: tuple[str, int] | None = None  # live Foxglove view (host, port)
    # "pty": the emulator serves a real pty from a thread, as `p2dx sim`; "process": the same
    # from a process of its own (no GIL shared with the loop; the demo); "batch": the driver
    # and the emulator joined in this thread (sim_device.batch), for studies.
    link: str = "pty"
    files: bool = True  # write the run folder and report (False: metrics in memory only)
    # a goal the world offers no route to is a mistake (ScenarioError) unless this is False:
    # then the mission runs with no ideal column, to show what it makes of it (unreachable)
    require_route: bool = True
    # the emulator's ground truth (true pose, clearance, its own sonar minimum per SIP) and the
    # Truth column it gives; a study that only counts collisions can do without (a quarter of
    # the emulator's time goes into the truth row's body clearance)
    truth: bool = True


@dataclass(slots=True)
class DemoResult:
    """Outcome of one emulated mission."""

    metrics: dict[str, Any]
    exit_code: int
    out_dir: Path
    mission: Any = None  # fusion_runtime.mission.MissionOutcome
    emulator: Any = None  # sim_device.emulator.Emulator (stopped)


def _parse_start(text: str | None, world_start: tuple[float, float, float]) -> tuple[float, float, float]:
    if text is None:
        return world_start
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
        if len(vals) not in (2, 3):
            raise ValueError
    except ValueError:
        raise ScenarioError(f"--start: expected X,Y[,TH] in metres and degrees, got {text!r}") from None
    return vals[0] * 1000, vals[1] * 1000, math.radians(vals[2] if len(vals) == 3 else 0.0)


def run_office_mission(opts: DemoOptions,
                       progress: Callable[[CycleRecord, float], None] | None = None) -> DemoResult:
    """Emulator (lockstep unless realtime) + mission + metrics + report; returns the result.

    ``progress`` is called every cycle with the record and the distance to the goal (mm).
    """
    cfg = opts.cfg or Config()
    try:
        world = load_world(opts.world)
    except (OSError, LookupError, ValueError) as exc:
        raise ScenarioError(f"--world {opts.world}: {exc}") from None
    start = _parse_start(opts.start, world.start)
    goal = opts.goal if opts.goal is not None else world.goal
    if goal is None:
        raise ScenarioError(f"--goal: world {world.name} has no goal; give one")
    # the ideal column of Table 3 (none for a goal the world closes off)
    ideal: dict[str, float] | None = None
    try:
        route = route_for(world, start[:2], goal)
    except NoRouteError as exc:
        if opts.require_route:
            raise ScenarioError(f"--goal: {exc}") from None
    else:
        ideal = ideal_metrics(route.length_mm,
                              route_smoothness_deg(route.points, cfg.metrics.v_max_mm_s,
                                                   cfg.metrics.smoothness_period_s),
                              route.min_clearance_mm, cfg.metrics.v_max_mm_s,
                              cfg.metrics.smoothness_period_s)
    out = opts.out_dir
    if opts.files:
        out.mkdir(parents=True, exist_ok=True)
    faults = opts.faults or FaultSettings(corrupt_rate=opts.corrupt, drop_rate=opts.drop)
    settings = EmulatorSettings(world=opts.world, pose=(start[0], start[1], math.degrees(start[2])),
                                seed=opts.seed, faults=faults, sonar_model=opts.sonar_model,
                                sonar_noise_mm=opts.sonar_noise_mm,
                                sonar_throwaway_prob=opts.sonar_throwaway_prob)
    if opts.link == "process" and opts.foxglove is not None:
        raise ScenarioError("--foxglove shows the emulator's truth live: it needs the emulator "
                            "in this process (link pty), not in a process of its own")
    tmp_dir = Path(tempfile.mkdtemp(prefix="p2dx-demo-"))
    truth_path = out / "truth.jsonl" if opts.files else tmp_dir / "truth.jsonl"
    truth_fh: IO[str] | None = None
    emu: Emulator | None = None
    if opts.link == "process" and not opts.truth:
        raise ScenarioError("the emulator process reports collisions through its truth file")
    if opts.link != "process":
        if opts.truth:
            truth_fh = truth_path.open("w", encoding="utf-8") if opts.files else io.StringIO()
        emu = Emulator(settings, truth=truth_fh)
    map_path = WORLDS.get(opts.world)
    run_info = {
        "world": world.name,
        "map": str(map_path.resolve()) if map_path is not None else str(Path(opts.world).resolve()),
        "segments": world.segments.tolist(),
        "start": [start[0], start[1], math.degrees(start[2])],
        "goal": list(goal),
        "seed": opts.seed,
        "emulator": f"realtime x{opts.speed:g}" if opts.realtime else f"lockstep ({opts.link})",
        "ideal": ideal,
        "sonar_model": opts.sonar_model,
        "sonar_noise_mm": opts.sonar_noise_mm,
    }
    view = None
    counters: dict[str, Any] = {}
    try:
        with _emulator_link(emu, settings, opts, tmp_dir, truth_path, counters) as (port, make_driver):
            if emu is not None:
                view = emulated_view(cfg.robot.name, emu, world, start, live=opts.foxglove,
                                     record=opts.record, quiet=opts.quiet,
                                     lockstep=not opts.realtime)
            mission = run_mission(MissionOptions(
                port=port, goal_mm=goal, cfg=cfg, out_dir=out if opts.files else None,
                record=opts.record, run_info=run_info, progress=progress, origin=start,
                extra_listeners=[view] if view is not None else [],
                record_sink=view.json_sink() if view is not None and opts.record else None,
                lossless_telemetry=not opts.realtime,
                make_driver=make_driver,
            ))
    finally:
        if view is not None:
            view.close()
        truth_text = truth_fh.getvalue() if isinstance(truth_fh, io.StringIO) else None
        if truth_fh is not None:
            truth_fh.close()
    if truth_text is not None:
        truth_rows = [json.loads(line) for line in truth_text.splitlines() if line]
    else:
        truth_rows = read_jsonl(truth_path) if opts.truth else []
    shutil.rmtree(tmp_dir, ignore_errors=True)
    if emu is not None:
        c, f = emu.device.counters, emu.faults.counters
        counters.update({"sips": c.sips, "collisions": emu.robot.collisions,
                         "dropped_sips": f.dropped_sips, "corrupted_bytes_out": f.corrupted_bytes_out,
                         "corrupted_bytes_in": f.corrupted_bytes_in})
    m = dict(mission.metrics)
    last_truth = int(truth_rows[-1].get("collisions") or 0) if truth_rows else 0
    collisions = int(counters.get("collisions", last_truth))
    m["collisions"] = collisions
    m["ideal"] = ideal
    if truth_rows:
        tm, _ = truth_metrics(truth_rows, cfg.metrics.smoothness_period_s)
        m["truth"] = tm
        last = truth_rows[-1]
        m["final_error_true_m"] = math.hypot(goal[0] - last["x_mm"], goal[1] - last["y_mm"]) / 1000
    m["smoothness_period_s"] = cfg.metrics.smoothness_period_s
    m["cycle_compute_us_p50"] = _pct(mission.result.compute_us, 50)
    m["cycle_compute_us_p99"] = _pct(mission.result.compute_us, 99)
    m["emulator"] = {k: counters.get(k) for k in ("sips", "dropped_sips", "corrupted_bytes_out",
                                                  "corrupted_bytes_in")}
    if opts.files:
        write_metrics(out, m)
        write_report(out, world.segments)
    ok = m["goal_reached"] and collisions == 0
    code = 130 if mission.result.outcome == "interrupted" else (0 if ok else 1)
    return DemoResult(m, code, out, mission, emu)


_ROUTES: dict[tuple[bytes, tuple[float, float], tuple[float, float]], Route] = {}


def route_for(world: World, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> Route:
    """The ideal route, planned once per world geometry, start and goal: a study runs the same
    world with every fusion method, and planning costs more than a short mission."""
    key = (world.walls.tobytes() + b"|" + world.obstacles.tobytes(), start_xy, goal_xy)
    if key not in _ROUTES:
        if len(_ROUTES) > 256:
            _ROUTES.clear()
        _ROUTES[key] = ideal_route(world, start_xy, goal_xy, 250.0)
    return _ROUTES[key]


@contextmanager
def _emulator_link(emu: Emulator | None, settings: EmulatorSettings, opts: DemoOptions, tmp: Path,
                   truth: Path, counters: dict[str, Any]
                   ) -> Iterator[tuple[str, Callable[[str, DriverSettings], Driver] | None]]:
    """(port, driver factory) for the emulated robot: a pty served from a thread (``emu``), the
    batch link (``emu``), or a pty served by a process of its own (built from ``settings``,
    writing ``truth``; its counters land in ``counters`` when it stops)."""
    if opts.link == "batch":
        if opts.realtime or emu is None:
            raise ScenarioError("--realtime needs a pty link; the batch link runs in lockstep")
        link = BatchLink(emu, Path(opts.world).stem)

        def make_driver(url: str, st: DriverSettings) -> Driver:
            return Driver(url, st, clock=link.clock, link_factory=link.open, sleep=link.sleep)

        try:
            yield link.url, make_driver
        finally:
            emu.close_truth()
        return
    if opts.link not in ("pty", "process"):
        raise ScenarioError(f"link must be pty, process or batch, got {opts.link!r}")
    path = str(tmp / "robot")  # stable path: survives the device reopening its pty
    serve = ServeOptions(link=path, lockstep=not opts.realtime, lockstep_timeout_s=0.5,
                         speed=opts.speed)
    if emu is None:
        proc = EmulatorProcess(settings, serve, truth, tmp / "emulator.json")
        try:
            with proc:
                yield path, None
        finally:
            counters.update(proc.summary)
        return
    server = Server(emu, serve)
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    try:
        yield path, None
    finally:
        server.stop()
        th.join(timeout=5)
        server.close()


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]
