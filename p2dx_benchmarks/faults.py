"""Fault benchmarks: seeded connects under line noise, and the fault suite (the office mission in
lockstep for many seeds and fault mixes). Figures only; nothing here passes or fails.

    python -m p2dx_benchmarks.faults --connects 200          # connect success n/200
    python -m p2dx_benchmarks.faults --seeds 50              # fault suite, every mix
    python -m p2dx_benchmarks.faults --seeds 5 --mix corrupt,motors_wait
    python -m p2dx_benchmarks.faults --seeds 100 --mix harsh,harsh_no_recovery   # opt-in mixes
    python -m p2dx_benchmarks.faults --seeds 100 --mix corrupt,corrupt_no_guard

Times: ``elapsed`` is the mission's simulated time (s) as the runtime saw it; ``wall`` is wall
time (s) for the whole run including connect and report.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from p2dx_bridge.errors import ConnectError

__all__ = ["ConnectResult", "connect_once", "run_connects", "MIXES", "OPT_IN_MIXES", "run_suite",
           "main"]


# --------------------------------------------------------------------------- connects
@dataclass(slots=True)
class ConnectResult:
    """One seeded connect: did it end with SIPs flowing and the motors on."""

    seed: int
    ok: bool
    tries: int = 0
    resent: int = 0
    wall_s: float = 0.0
    error: str = ""
    stale_session: bool = False


def connect_once(seed: int, corrupt: float = 0.01, drop: float = 0.05, stale: bool = False,
                 sips: int = 10, lockstep_timeout_s: float = 0.5) -> ConnectResult:
    """Connect the driver to a fresh lockstep emulator over a pty with the given faults
    (corrupt: fraction of bytes flipped both ways; drop: fraction of SIPs not sent), then
    read ``sips`` SIPs. ``stale``: a client first opens a session and dies without CLOSE.

    Success: ``connect()`` returned, the SIPs came, and the last one says motors on."""
    from p2dx_bridge.driver import Driver
    from p2dx_bridge.errors import P2dxError
    from sim_device.emulator import Emulator, EmulatorSettings
    from sim_device.faults import FaultSettings
    from sim_device.serve import ServeOptions, Server

    emu = Emulator(EmulatorSettings(world="open_room", seed=seed,
                                    faults=FaultSettings(corrupt_rate=corrupt, drop_rate=drop)))
    server = Server(emu, ServeOptions(lockstep=True, lockstep_timeout_s=lockstep_timeout_s))
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    t0 = time.monotonic()
    res = ConnectResult(seed, False, stale_session=stale)
    try:
        assert server.pty_path is not None
        if stale:
            _leave_session_open(server.pty_path)
        with Driver(server.pty_path) as drv:
            info = drv.connect()
            res.tries, res.resent = info.tries, info.resent
            got = 0
            deadline = time.monotonic() + 10.0
            while got < sips and time.monotonic() < deadline:
                if drv.wait_sip(0.5) is not None:
                    got += 1
                drv.drive(0, 0)
            st = drv.state
            res.ok = got >= sips and st is not None and st.motors_enabled
            if not res.ok:
                res.error = f"{got} SIPs, motors {'on' if st and st.motors_enabled else 'off'}"
    except P2dxError as exc:
        res.error = str(exc)
    finally:
        res.wall_s = time.monotonic() - t0
        server.stop()
        th.join(timeout=5)
        server.close()
    return res


def _leave_session_open(path: str) -> None:
    """A client that handshakes, opens, sends junk and dies without CLOSE."""
    from p2dx_bridge.commands import Command, Sync, encode_command
    from p2dx_bridge.transport import open_link

    link = open_link(path)
    try:
        link.write(b"WMS2\r")
        for s in range(3):
            link.write(encode_command(Sync(s)))
            link.read(0.1)
        link.write(encode_command(Command.OPEN, 1) + encode_command(Command.PULSE))
        link.read(0.2)
        link.write(b"\xfa\xfb\x09garbage")
    finally:
        link.close()


def run_connects(n: int, corrupt: float = 0.01, drop: float = 0.05, first_seed: int = 0,
                 stale_every: int = 4,
                 report: Callable[[ConnectResult], None] | None = None) -> dict[str, Any]:
    """``n`` seeded connects; every ``stale_every``-th first finds a session a dead client left
    open (0 = never). Returns counts and the failures."""
    results = []
    for i in range(n):
        stale = stale_every > 0 and i % stale_every == stale_every - 1
        r = connect_once(first_seed + i, corrupt, drop, stale)
        results.append(r)
        if report is not None:
            report(r)
    walls = [r.wall_s for r in results]
    return {
        "n": n, "ok": sum(r.ok for r in results), "corrupt": corrupt, "drop": drop,
        "stale_sessions": sum(r.stale_session for r in results),
        "retried": sum(r.tries > 1 for r in results),
        "resent_commands": sum(r.resent for r in results),
        "wall_s_median": _median(walls), "wall_s_max": max(walls) if walls else math.nan,
        "failures": [{"seed": r.seed, "error": r.error} for r in results if not r.ok],
    }


# ------------------------------------------------------------------------- fault suite
@dataclass(frozen=True, slots=True)
class Mix:
    """One fault mix: emulator faults, runtime overrides, and the outcomes it calls for."""

    name: str
    faults: dict[str, float]
    loop: dict[str, Any] = field(default_factory=dict)
    expect: tuple[str, ...] = ("goal",)
    describe: str = ""


MIXES: tuple[Mix, ...] = (
    Mix("clean", {}, describe="no faults"),
    Mix("corrupt", {"corrupt_rate": 0.01, "drop_rate": 0.05},
        describe="1 % bytes flipped both ways + 5 % SIPs dropped"),
    Mix("sip_stall", {"stall_ms": 300.0, "stall_every_s": 4.0},
        describe="SIP stream pauses 300 ms every 4 s"),
    Mix("close_reopen", {"close_after_s": 15.0, "reopen_after_s": 1.0}, {"on_link_loss": "resume"},
        describe="link closed at 15 s, reopened 1 s later; --on-link-loss resume"),
    Mix("close_stop", {"close_after_s": 15.0, "reopen_after_s": 1.0}, expect=("link_lost",),
        describe="the same with --on-link-loss stop"),
    Mix("reset", {"reset_after_s": 15.0}, {"on_link_loss": "resume"},
        describe="reset notice at 15 s; --on-link-loss resume"),
    Mix("motors_wait", {"motors_off_at_s": 10.0, "motors_on_at_s": 20.0}, {"on_motors_off": "wait"},
        describe="motors off at 10 s, back at 20 s; --on-motors-off wait"),
    Mix("motors_stop", {"motors_off_at_s": 10.0}, expect=("motors_disabled",),
        describe="motors off at 10 s for good; --on-motors-off stop"),
    Mix("jam_backoff", {"jam_at_s": 10.0, "jam_for_s": 4.0}, {"on_stall": "backoff"},
        describe="wheels jammed forward at 10 s for 4 s; --on-stall backoff"),
    Mix("jam_stop", {"jam_at_s": 10.0, "jam_for_s": 4.0}, expect=("stalled",),
        describe="the same with --on-stall stop"),
)

#: every outcome that ends a mission by itself (all but Ctrl-C), and a connect that failed
BOUNDED = ("goal", "link_lost", "timeout", "stopped", "motors_disabled", "stalled",
           "no_progress", "connect_failed")

#: opt-in mixes, chosen by name only: a link far worse than the targets are set for, with and
#: without the no-progress recovery, and the corrupt mix without the turn guard, to compare;
#: what they call for is only that every run ends
OPT_IN_MIXES: tuple[Mix, ...] = (
    Mix("harsh", {"corrupt_rate": 0.02, "drop_rate": 0.10}, expect=BOUNDED,
        describe="2 % bytes flipped both ways + 10 % SIPs dropped"),
    Mix("harsh_no_recovery", {"corrupt_rate": 0.02, "drop_rate": 0.10},
        {"progress_recoveries": 0}, expect=BOUNDED,
        describe="the same with loop.progress_recoveries = 0"),
    Mix("corrupt_no_guard", {"corrupt_rate": 0.01, "drop_rate": 0.05}, {"turn_guard": False},
        expect=BOUNDED, describe="the corrupt mix with loop.turn_guard = false"),
)


@dataclass(slots=True)
class SuiteRun:
    """One seeded mission of one mix."""

    mix: str
    seed: int
    outcome: str
    expected: bool
    elapsed_s: float
    wall_s: float
    collisions: int
    message: str = ""


def _suite_config(loop: dict[str, Any]) -> Any:
    from fusion_runtime.config import Config

    cfg = Config()
    cfg = cfg.model_copy(update={"telemetry": cfg.telemetry.model_copy(update={"enabled": False})})
    if loop:
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update=loop)})
    return cfg


def run_one(mix: Mix, seed: int, out_root: Path, link: str = "pty", files: bool = True,
            world: str = "office") -> SuiteRun:
    """The office mission in lockstep with ``mix``'s faults for ``seed``, over ``link`` (pty, or
    batch: the same bytes in one process, and deterministic); ``files``: keep a run folder.
    ``world``: ``office``, or ``random`` for the random office of the same seed
    (p2dx_maps.world_gen), from its own start to its own goal."""
    from fusion_runtime.experiments.office import DemoOptions, run_office_mission
    from sim_device.faults import FaultSettings

    out = out_root / f"{mix.name}-{seed}"
    t0 = time.monotonic()
    world_arg = world
    if world == "random":
        from p2dx_benchmarks.suite_mission import random_office_map

        out_root.mkdir(parents=True, exist_ok=True)
        map_path = out_root / f"random_office_{seed}.map"
        map_path.write_text(random_office_map(seed), encoding="utf-8")
        world_arg = str(map_path)
    opts = DemoOptions(world=world_arg, seed=seed, cfg=_suite_config(mix.loop), out_dir=out,
                       quiet=True, faults=FaultSettings(**mix.faults), link=link, files=files)
    try:
        res = run_office_mission(opts)
    except ConnectError as exc:
        return SuiteRun(mix.name, seed, "connect_failed", "connect_failed" in mix.expect,
                        math.nan, time.monotonic() - t0, 0, str(exc))
    wall = time.monotonic() - t0
    m = res.metrics
    outcome = str(m.get("outcome"))
    elapsed = float(m.get("mission_elapsed_s", math.nan))
    return SuiteRun(mix.name, seed, outcome, outcome in mix.expect, elapsed, wall,
                    int(m.get("collisions", 0)), res.mission.result.message)


def run_suite(seeds: Sequence[int], mixes: Sequence[Mix] = MIXES,
              report: Callable[[SuiteRun], None] | None = None,
              keep: Path | None = None, link: str = "batch",
              world: str = "office") -> list[dict[str, Any]]:
    """Every mix for every seed; one summary row per mix. ``keep``: the run folder of every run
    that did not end as expected goes there (``<mix>-<seed>``). ``link``: batch (default: in
    memory, and an unexpected run is run again with files, which gives the same run) or pty.
    ``world``: as for :func:`run_one`."""
    import shutil

    rows = []
    with tempfile.TemporaryDirectory(prefix="p2dx-faults-") as tmp:
        for mix in mixes:
            runs = []
            for seed in seeds:
                r = run_one(mix, seed, Path(tmp), link=link, files=link != "batch", world=world)
                runs.append(r)
                if keep is not None and not r.expected:
                    name = f"{mix.name}-{seed}"
                    if link == "batch":
                        run_one(mix, seed, Path(tmp), link=link, files=True, world=world)
                    shutil.copytree(Path(tmp) / name, keep / name, dirs_exist_ok=True)
                if report is not None:
                    report(r)
            el = [r.elapsed_s for r in runs if math.isfinite(r.elapsed_s)]
            rows.append({
                "mix": mix.name, "describe": mix.describe, "expect": list(mix.expect),
                "n": len(runs), "goal": sum(r.outcome == "goal" for r in runs),
                "as_expected": sum(r.expected for r in runs),
                "outcomes": dict(Counter(r.outcome for r in runs)),
                "collisions": sum(r.collisions for r in runs),
                "runs_with_collisions": sum(r.collisions > 0 for r in runs),
                "clean_goal": sum(r.outcome == "goal" and r.collisions == 0 for r in runs),
                "elapsed_s_median": _median(el),
                "elapsed_s_min": min(el) if el else math.nan,
                "elapsed_s_max": max(el) if el else math.nan,
                "wall_s_median": _median([r.wall_s for r in runs]),
                "unexpected": [{"seed": r.seed, "outcome": r.outcome, "message": r.message}
                               for r in runs if not r.expected],
            })
    return rows


def format_suite(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of the suite rows."""
    lines = ["| mix | n | goal | goal, no collision | as expected | outcomes | "
             "runs w/ collisions (total) | elapsed s: median [min..max] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        outs = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        lines.append(f"| {r['mix']} | {r['n']} | {r['goal']} | {r['clean_goal']} | "
                     f"{r['as_expected']} | {outs} | "
                     f"{r['runs_with_collisions']} ({r['collisions']}) | "
                     f"{r['elapsed_s_median']:.1f} [{r['elapsed_s_min']:.1f}.."
                     f"{r['elapsed_s_max']:.1f}] |")
    return "\n".join(lines)


def _median(values: Sequence[float]) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    mid = len(s) // 2
    return float(s[mid]) if len(s) % 2 else float((s[mid - 1] + s[mid]) / 2)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``--connects N`` and/or ``--seeds N [--mix a,b]``."""
    p = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.faults", description=__doc__)
    p.add_argument("--connects", type=int, default=0, help="seeded connects under noise")
    p.add_argument("--corrupt", type=float, default=0.01, help="connects: byte flip rate")
    p.add_argument("--drop", type=float, default=0.05, help="connects: SIP drop rate")
    p.add_argument("--seeds", type=int, default=0, help="fault suite: seeds per mix")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--mix", help="fault suite: comma-separated mix names (default: all but the "
                                 "opt-in harsh, harsh_no_recovery, corrupt_no_guard)")
    p.add_argument("--keep", metavar="DIR", help="fault suite: keep run folders of unexpected ends")
    p.add_argument("--link", choices=("batch", "pty"), default="batch",
                   help="fault suite: the emulator in this process (batch, default) or on a pty")
    p.add_argument("--world", choices=("office", "random"), default="office",
                   help="fault suite: the office, or each seed's random office (its own start "
                        "and goal)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    if args.connects <= 0 and args.seeds <= 0:
        p.error("give --connects N and/or --seeds N")
    known = {m.name: m for m in (*MIXES, *OPT_IN_MIXES)}
    mixes = list(MIXES)
    if args.mix:
        names = [n.strip() for n in args.mix.split(",") if n.strip()]
        bad = [n for n in names if n not in known]
        if bad:
            p.error(f"--mix: unknown {', '.join(bad)}; known: {', '.join(known)}")
        mixes = [known[n] for n in names]
    out: dict[str, Any] = {"cpus": os.cpu_count()}
    if args.connects > 0:
        def _c(r: ConnectResult) -> None:
            mark = "ok" if r.ok else f"FAIL {r.error}"
            print(f"connect seed {r.seed}: {mark} (tries {r.tries}, {r.wall_s:.2f} s)",
                  file=sys.stderr)

        c = run_connects(args.connects, args.corrupt, args.drop, args.first_seed, report=_c)
        out["connects"] = c
        if not args.json:
            print(f"connects: {c['ok']}/{c['n']} succeeded (corrupt {c['corrupt']:g} both ways, "
                  f"SIP drop {c['drop']:g}; {c['stale_sessions']} found a stale session; "
                  f"{c['retried']} needed more than one try; {c['resent_commands']} commands "
                  f"re-sent; wall median {c['wall_s_median']:.2f} s, max {c['wall_s_max']:.2f} s)")
            for f in c["failures"]:
                print(f"  failed seed {f['seed']}: {f['error']}")
    if args.seeds > 0:
        def _r(r: SuiteRun) -> None:
            mark = "as expected" if r.expected else "UNEXPECTED"
            print(f"{r.mix} seed {r.seed}: {r.outcome} ({mark}, {r.elapsed_s:.1f} s simulated, "
                  f"{r.wall_s:.1f} s wall, {r.collisions} collisions)", file=sys.stderr)

        seeds = range(args.first_seed, args.first_seed + args.seeds)
        rows = run_suite(seeds, mixes, report=_r, keep=Path(args.keep) if args.keep else None,
                         world=args.world,
                         link=args.link)
        out["suite"] = rows
        if not args.json:
            print(format_suite(rows))
            for r in rows:
                for u in r["unexpected"]:
                    print(f"  {r['mix']} seed {u['seed']}: {u['outcome']}: {u['message']}")
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
