"""What the map does not have: random offices where the building differs from its map.

Three cases per office, each run through the emulator (batch link, lockstep), the emulator
driving in the changed building:
- ``box``: a map mission, and a box of 600 mm across the middle of the route's longest
  leg that the map does not have. The sonar finds it, the route is planned again round it;
  expected: the goal, no collision, when the building still has a route for the body (the
  suite's check, ``solvable``), else ``unreachable``.
- ``closed``: a map mission, and a closed square room of walls round the goal that the map
  does not have. Expected: ``unreachable`` within 60 s of robot time, no collision.
- ``closed_nomap``: the same building without a map (the suite's mission). With unseen cells
  free there is always some way left outside what it has seen, so this one may wander for
  long; its figures are printed for comparison.
By the emulator's truth (collisions, clearance). Figures only; nothing here is asserted.

    python -m p2dx_benchmarks.unmapped --offices 20              # offices 0..19
    python -m p2dx_benchmarks.unmapped --offices 20 --first 3000 # offices never run before
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from p2dx_benchmarks.stats import percentile

__all__ = ["CASES", "box_across_route", "run_case", "main"]

CASES = ("box", "closed", "closed_nomap")
#: the robot time (s) within which a closed room is to be called unreachable
LIMIT_S = 60.0


def box_across_route(world: Any) -> tuple[float, float]:
    """The centre (mm) of the longest leg of ``world``'s route from its start to its goal
    (the map's own planner): where a box the map does not have blocks the direct way."""
    from fusion_runtime.config import Config
    from fusion_runtime.map_mission import route_planner

    route = route_planner(world, Config()).plan(world.start[:2], world.goal)
    pts = np.asarray(route.points)
    legs = np.hypot(*(pts[1:] - pts[:-1]).T)
    k = int(np.argmax(legs))
    mid = (pts[k] + pts[k + 1]) / 2.0
    return float(mid[0]), float(mid[1])


def run_case(case: str, seed: int, side_mm: float = 1400.0,
             box_mm: float = 600.0) -> dict[str, Any]:
    """Random office ``seed`` changed for ``case`` (see the module); the mission's row."""
    from p2dx_benchmarks.map_missions import run_map_mission
    from p2dx_benchmarks.suite_mission import BUDGET_MIN_S, budget_s, mission_config, route_check
    from p2dx_maps.map_format import dump_map
    from p2dx_maps.world import World, box_segments
    from p2dx_maps.world_gen import random_office, walled_in_goal

    tmp = Path(tempfile.mkdtemp(prefix="p2dx-unmapped-"))
    try:
        office = random_office(seed)
        assert office.goal is not None
        map_path, world_path = tmp / "map.map", tmp / "building.map"
        map_path.write_text(dump_map(office), encoding="utf-8")
        if case == "box":
            cx, cy = box_across_route(office)
            building = World(office.name, office.walls,
                             np.concatenate((office.obstacles.reshape(-1, 4),
                                             box_segments(cx, cy, box_mm, box_mm))),
                             office.start, office.goal)
        else:
            building = walled_in_goal(office, side_mm)
        world_path.write_text(dump_map(building), encoding="utf-8")
        solvable, _ = route_check(str(world_path))
        if case == "closed_nomap":
            from fusion_runtime.experiments.office import DemoOptions, run_office_mission

            budget = max(BUDGET_MIN_S, budget_s(str(map_path)))
            res = run_office_mission(DemoOptions(world=str(world_path), goal=None,
                                                 cfg=mission_config("dif", budget),
                                                 out_dir=tmp / "out", quiet=True, seed=seed,
                                                 link="batch", files=False, truth=False,
                                                 require_route=False))
            m = res.metrics
            return {"case": case, "seed": seed, "solvable": solvable, "outcome": m.get("outcome"),
                    "robot_s": float(m["elapsed_time_s"]), "replans": int(m["safety"]["replans"]),
                    "collisions": int(m["collisions"]), "clearance_min_mm": math.nan,
                    "after_near_goal_s": math.nan}
        gx, gy = office.goal
        r = run_map_mission(map_path, f"{gx / 1000:.3f},{gy / 1000:.3f}", seed,
                            start="0,0,0", world=world_path)
        return {"case": case, "seed": seed, "solvable": solvable, "outcome": r.outcome,
                "robot_s": r.elapsed_s,
                "replans": r.replans, "collisions": r.collisions,
                "clearance_min_mm": r.clearance_min_mm,
                "after_near_goal_s": r.elapsed_s - r.near_goal_s}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    times = [r["robot_s"] for r in rows]
    right = [r for r in rows if r["outcome"] == ("goal" if r["solvable"] else "unreachable")
             and not r["collisions"]]
    out: dict[str, Any] = {
        "n": len(rows), "solvable": sum(1 for r in rows if r["solvable"]),
        "outcomes": dict(collections.Counter(str(r["outcome"]) for r in rows)),
        # the goal when a route exists, unreachable when none does, and no collision
        "right": len(right),
        "robot_s_median": percentile(times, 50.0), "robot_s_max": max(times),
        "collision_runs": sum(1 for r in rows if r["collisions"]),
        "replans_median": percentile([float(r["replans"]) for r in rows], 50.0),
    }
    if rows[0]["case"] == "closed":
        after = [r["after_near_goal_s"] for r in rows]
        out["after_near_goal_s_median"] = percentile(after, 50.0)
        out["after_near_goal_s_max"] = max(after)
        out["unreachable_within_limit"] = sum(1 for r in rows if r["outcome"] == "unreachable"
                                              and r["robot_s"] <= LIMIT_S)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.unmapped",
                                description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--offices", type=int, default=20, help="how many random offices")
    p.add_argument("--first", type=int, default=0, help="the first office's seed")
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {CASES}")
    p.add_argument("--json", action="store_true", help="the rows as JSON on stdout")
    args = p.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    wrong = [c for c in cases if c not in CASES]
    if wrong or not cases:
        p.error(f"--cases: unknown case {wrong[0]!r}; choose from {', '.join(CASES)}"
                if wrong else "--cases: none given")
    if args.offices < 1:
        p.error("--offices must be at least 1")
    result: dict[str, Any] = {"first": args.first, "offices": args.offices, "cases": {}}
    for case in cases:
        rows = []
        for seed in range(args.first, args.first + args.offices):
            row = run_case(case, seed)
            rows.append(row)
            if not args.json:
                print(f"{case:12s} office {seed:5d}  "
                      f"{'solvable' if row['solvable'] else 'closed  '}  {row['outcome']:12s} "
                      f"{row['robot_s']:6.1f} s  replans {row['replans']:2d}  "
                      f"collisions {row['collisions']}  after near goal "
                      f"{row['after_near_goal_s']:5.1f} s", flush=True)
        result["cases"][case] = {"summary": _summary(rows), "rows": rows}
        if not args.json:
            print(case, json.dumps(result["cases"][case]["summary"]), flush=True)
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
