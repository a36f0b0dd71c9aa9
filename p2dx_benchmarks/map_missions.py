"""Map missions over many seeds on the batch link: `p2dx run --map` as a user runs it against
`p2dx sim --lockstep`, but with the driver and the emulator in one process, so that a run
depends only on its map, goal, seed and configuration. Figures only; nothing here passes or
fails.

    python -m p2dx_benchmarks.map_missions --map AMROffice.map --seeds 10
    python -m p2dx_benchmarks.map_missions --map AMROffice.map --goals room1,Outside --seeds 20 \\
        --compare turn_guard                 # the same runs with loop.turn_guard = false
    python -m p2dx_benchmarks.map_missions --seeds 10 --localization mcl  # as `p2dx run --map`

Seed 0 is the emulator as `p2dx sim` starts it (exact odometry, no sonar noise); seed k > 0
adds 20 mm of sonar noise and 1 % of odometry error, drawn from k. Without ``--map`` the map
is AMRISim's AMROffice.map from $P2DX_AMROFFICE_MAP or $AMRISIM. ``collisions`` are the
emulator's own (the body touched a wall), not what the runtime believed.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["MapRun", "configured", "run_map_mission", "run_map_suite", "format_map_suite", "main"]

#: sonar noise (mm std) and relative odometry error of a seed above 0
NOISE_MM = 20.0
ODOMETRY_ERROR = 0.01
#: how near the goal (mm) a body counts as having come within sonar sight of it
NEAR_GOAL_MM = 3000.0


@dataclass(slots=True)
class MapRun:
    """One map mission: its goal and seed, how it ended and what the emulator saw."""

    goal: str
    seed: int
    outcome: str
    elapsed_s: float  # the mission's robot time (s)
    wall_s: float
    collisions: int
    turn_guards: int
    final_error_mm: float
    # by the emulator's truth: the published pose's error at each SIP (p95, max) and the
    # true distance from the goal at the end, all mm
    pose_error_p95_mm: float = math.nan
    pose_error_max_mm: float = math.nan
    true_goal_error_mm: float = math.nan
    # the body's true clearance from every solid at each SIP: least and 5th percentile, mm
    clearance_min_mm: float = math.nan
    clearance_p5_mm: float = math.nan
    replans: int = 0  # routes the mission took from the sonar grid
    near_goal_s: float = math.nan  # robot s when the body first came NEAR_GOAL_MM from the goal


class _Truth:
    """Listener: at every state, the published pose against the emulator's true pose, and
    the true body's clearance."""

    def __init__(self, emu: Any, goal_xy: tuple[float, float]) -> None:
        self.emu = emu
        self.goal_xy = goal_xy
        self.errors: list[float] = []
        self.clearances: list[float] = []
        self.near_goal_s = math.nan  # mission time (s) the body first came NEAR_GOAL_MM near

    def on_state(self, s: Any) -> None:
        robot = self.emu.robot
        x, y, _ = robot.true_pose
        self.errors.append(math.hypot(s.x_mm - x, s.y_mm - y))
        self.clearances.append(robot.clearance_mm(self.emu.world))
        if (self.near_goal_s != self.near_goal_s
                and math.hypot(self.goal_xy[0] - x, self.goal_xy[1] - y) <= NEAR_GOAL_MM):
            self.near_goal_s = float(s.t)


def configured(values: dict[str, Any] | None) -> Any:
    """The default configuration with telemetry off and ``values`` set: a key "section.key"
    sets that section's key, a plain key the [loop] one, each section validated as a
    configuration file's is. Raises ValueError naming a wrong section, key or value."""
    from fusion_runtime.config import Config

    cfg = Config()
    sections: dict[str, dict[str, Any]] = {"telemetry": {"enabled": False}}
    for key, value in (values or {}).items():
        sec, _, name = key.rpartition(".")
        sections.setdefault(sec or "loop", {})[name] = value
    update = {}
    for sec, vals in sections.items():
        part = getattr(cfg, sec, None)
        if part is None or not hasattr(part, "model_dump"):
            raise ValueError(f"no configuration section [{sec}]")
        unknown = sorted(set(vals) - set(type(part).model_fields))
        if unknown:
            raise ValueError(f"[{sec}] has no key {unknown[0]!r}")
        update[sec] = type(part).model_validate({**part.model_dump(), **vals})
    return cfg.model_copy(update=update)


def run_map_mission(map_path: Path, goal: str, seed: int, loop: dict[str, Any] | None = None,
                    model: str = "p3dx", out_dir: Path | None = None, *,
                    start: str | None = None, localization: str = "off",
                    odometry_bias: tuple[float, float, float] = (1.0, 1.0, 1.0),
                    world: Path | None = None) -> MapRun:
    """The mission from ``start`` (default the map's home) to ``goal`` (a cairn name or X,Y
    in m) with the default configuration, telemetry off, ``loop`` overriding [loop] keys
    (a key "section.key" another section's); ``out_dir``: write its run folder there;
    ``localization`` "mcl" localizes on the map;
    ``odometry_bias`` is the emulator's systematic odometry error (left, right, track);
    ``world``: the building the emulator drives in when it is not the map (boxes or walls the
    map does not have)."""
    from fusion_runtime.localization import localizer_factory
    from fusion_runtime.map_mission import plan_map_mission
    from fusion_runtime.mission import MissionOptions, run_mission
    from p2dx_bridge.driver import Driver, DriverSettings
    from sim_device.batch import BatchLink
    from sim_device.emulator import Emulator, EmulatorSettings

    cfg = configured(loop)
    mission = plan_map_mission(map_path, goal, start, cfg)
    sx, sy, sth = mission.start
    noisy = seed > 0
    emu = Emulator(EmulatorSettings(world=str(world or map_path),
                                    pose=(sx, sy, math.degrees(sth)),
                                    model=model, seed=seed,
                                    sonar_noise_mm=NOISE_MM if noisy else 0.0,
                                    odometry_error=ODOMETRY_ERROR if noisy else 0.0,
                                    odometry_bias=odometry_bias))
    link = BatchLink(emu, mission.goal_name)
    watch = _Truth(emu, mission.goal)
    extra: list[Any] = [watch]  # the loop calls only the methods a listener has
    make_localizer = localizer_factory(
        mission.world, cfg.localization.model_copy(update={"seed": seed}), mission.start)

    def make(url: str, st: DriverSettings) -> Driver:
        return Driver(url, st, clock=link.clock, link_factory=link.open, sleep=link.sleep)

    t0 = time.perf_counter()
    out = run_mission(MissionOptions(port=link.url, goal_mm=mission.goal, cfg=cfg,
                                     route=mission.follower(cfg), origin=mission.start,
                                     map_world=mission.world,
                                     run_info=mission.run_info(cfg), out_dir=out_dir,
                                     make_driver=make, extra_listeners=extra,
                                     make_localizer=(make_localizer if localization == "mcl"
                                                     else None)))
    wall = time.perf_counter() - t0
    res = out.result
    errors = sorted(watch.errors) or [math.nan]
    clear = sorted(watch.clearances) or [math.nan]
    tx, ty, _ = emu.robot.true_pose
    return MapRun(goal, seed, res.outcome, float(out.metrics.get("mission_elapsed_s", math.nan)),
                  wall, int(emu.robot.collisions),
                  int(out.metrics.get("safety", {}).get("turn_guards", 0)),
                  float(res.final_error_mm), errors[min(len(errors) - 1,
                                                        int(0.95 * len(errors)))],
                  errors[-1], math.hypot(mission.goal[0] - tx, mission.goal[1] - ty),
                  clear[0], clear[int(0.05 * (len(clear) - 1))],
                  int(out.metrics.get("safety", {}).get("replans", 0)), watch.near_goal_s)


def run_map_suite(map_path: Path, goals: Sequence[str], seeds: Sequence[int],
                  loop: dict[str, Any] | None = None,
                  report: Callable[[MapRun], None] | None = None,
                  keep: Path | None = None, localization: str = "off") -> dict[str, Any]:
    """Every goal for every seed; one summary (n, goal, goal without collision, runs with
    collisions and their total, outcomes, elapsed median and range) and the runs. ``keep``:
    the run folder of every run that did not reach the goal without a collision goes there
    (``<goal>-<seed>``; a run is the same when run again). ``localization``: "off" (dead
    reckoning) or "mcl", as for :func:`run_map_mission`."""
    runs: list[MapRun] = []
    for goal in goals:
        for seed in seeds:
            r = run_map_mission(map_path, goal, seed, loop, localization=localization)
            if keep is not None and (r.outcome != "goal" or r.collisions):
                run_map_mission(map_path, goal, seed, loop, out_dir=keep / f"{goal}-{seed}",
                                localization=localization)
            runs.append(r)
            if report is not None:
                report(r)
    el = [r.elapsed_s for r in runs if r.outcome == "goal"]
    return {
        "loop": dict(loop or {}),
        "n": len(runs),
        "goal": sum(r.outcome == "goal" for r in runs),
        "clean_goal": sum(r.outcome == "goal" and r.collisions == 0 for r in runs),
        "runs_with_collisions": sum(r.collisions > 0 for r in runs),
        "collisions": sum(r.collisions for r in runs),
        "outcomes": dict(Counter(r.outcome for r in runs)),
        "elapsed_s_median": statistics.median(el) if el else math.nan,
        "elapsed_s_min": min(el) if el else math.nan,
        "elapsed_s_max": max(el) if el else math.nan,
        "wall_s_median": statistics.median(r.wall_s for r in runs) if runs else math.nan,
        "clearance_min_mm": min((r.clearance_min_mm for r in runs), default=math.nan),
        "clearance_min_median_mm": (statistics.median(r.clearance_min_mm for r in runs)
                                    if runs else math.nan),
        "clearance_p5_min_mm": min((r.clearance_p5_mm for r in runs), default=math.nan),
        "runs": [asdict(r) for r in runs],
    }


def format_map_suite(rows: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """A Markdown table: one row per configuration."""
    lines = ["| configuration | n | goal | goal, no collision | runs w/ collisions (total) | "
             "outcomes | elapsed s of the goals: median [min..max] | least body clearance "
             "mm: min, median | its 5th percentile: min |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows:
        outs = ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items()))
        lines.append(f"| {name} | {s['n']} | {s['goal']} | {s['clean_goal']} | "
                     f"{s['runs_with_collisions']} ({s['collisions']}) | {outs} | "
                     f"{s['elapsed_s_median']:.1f} [{s['elapsed_s_min']:.1f}.."
                     f"{s['elapsed_s_max']:.1f}] | {s['clearance_min_mm']:.0f}, "
                     f"{s['clearance_min_median_mm']:.0f} | {s['clearance_p5_min_mm']:.0f} |")
    return "\n".join(lines)


def _goal_names(map_path: Path) -> list[str]:
    """The map's Goal and GoalWithHeading cairns, in file order."""
    from p2dx_maps.worlds import load_world

    world = load_world(str(map_path))
    return [p.name for p in world.places if p.kind in ("Goal", "GoalWithHeading")]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``--map FILE --seeds N [--goals a,b] [--compare KEY]``."""
    from p2dx_benchmarks.emulator_bench import amroffice_map

    p = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.map_missions",
                                description="map missions on the batch link, many seeds")
    p.add_argument("--map", help="the .map file (default: AMROffice.map from $AMRISIM)")
    p.add_argument("--goals", help="comma-separated goal names (default: every Goal cairn)")
    p.add_argument("--seeds", type=int, default=5, help="seeds per goal, from --first-seed")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--compare", metavar="KEY", action="append", default=[],
                   help="also run with the boolean [loop] KEY set false (repeatable)")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                   help="a configuration value for every run, e.g. route.margin_mm=150 "
                        "(repeatable)")
    p.add_argument("--keep", metavar="DIR", help="keep the run folders of runs that did not "
                                                 "reach the goal without a collision")
    p.add_argument("--localization", choices=("off", "mcl"), default="off",
                   help="dead reckoning (default) or sonar localization on the map, as "
                        "`p2dx run --map` does by default")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    map_path = Path(args.map) if args.map else amroffice_map()
    if map_path is None or not map_path.is_file():
        p.error(f"--map {args.map}: map file not found" if args.map else
                "no --map, and AMROffice.map is not found: set AMRISIM or P2DX_AMROFFICE_MAP")
    goals = args.goals.split(",") if args.goals else _goal_names(map_path)
    if not goals:
        p.error(f"--map {map_path}: no Goal cairns; give --goals")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))

    def say(r: MapRun) -> None:
        if not args.json:
            print(f"{r.goal} seed {r.seed}: {r.outcome}, {r.collisions} collisions, "
                  f"{r.turn_guards} turn guards, {r.elapsed_s:.1f} s robot, {r.wall_s:.2f} s wall, "
                  f"clearance least {r.clearance_min_mm:.0f} mm, p5 {r.clearance_p5_mm:.0f} mm",
                  file=sys.stderr, flush=True)

    fixed: dict[str, Any] = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or "." not in key:
            p.error(f"--set {item}: expected SECTION.KEY=VALUE")
        fixed[key] = value  # the section's model converts and checks it
    try:
        configured(fixed)
    except ValueError as exc:
        p.error(f"--set: {str(exc).splitlines()[0]}")
    configs: list[tuple[str, dict[str, Any]]] = [("defaults", dict(fixed))]
    configs += [(f"{key} = false", {**fixed, key: False}) for key in args.compare]
    rows = []
    for name, loop in configs:
        keep = Path(args.keep) / name.replace(" = ", "-") if args.keep else None
        rows.append((name, run_map_suite(map_path, goals, seeds, loop, say, keep,
                                         args.localization)))
    if args.json:
        print(json.dumps({"map": str(map_path), "goals": goals, "seeds": seeds,
                          "configurations": {name: s for name, s in rows}}, indent=2))
    else:
        print(f"{map_path.name}: goals {', '.join(goals)}; seeds {seeds[0]}..{seeds[-1]}; "
              f"localization {args.localization}")
        print(format_map_suite(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
