"""`p2dx report`: rebuild Table 3 and the plots from a run folder or an .mcap recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from fusion_runtime.cli.errors import UsageError
from fusion_runtime.report.document import format_table3, load_run, rebuild_report
from fusion_runtime.report.from_mcap import run_folder_from_mcap
from fusion_runtime.report.rosbag import RosbagError, export_rosbag2

__all__ = ["add_report_parser", "cmd_report"]


def cmd_report(args: argparse.Namespace) -> int:
    """Rebuild report.md and the plots; print Table 3 and the report's path."""
    src = Path(args.run)
    if args.out and src.suffix != ".mcap":
        raise UsageError("--out: the folder to rebuild an .mcap into; a run folder is rebuilt "
                         "in place")
    if not args.rosbag2:
        given = [opt for opt, value, default in (
            ("--rosbag2-namespace", args.rosbag2_namespace, "/RosAria"),
            ("--rosbag2-storage", args.rosbag2_storage, "mcap")) if value != default]
        if given:
            raise UsageError(f"{', '.join(given)}: needs --rosbag2 DIR")
    if src.suffix == ".mcap":
        if not src.is_file():
            raise UsageError(f"{src}: no such recording")
        dest = Path(args.out) if args.out else src.with_suffix("")
        run_folder_from_mcap(src, dest)
        src = dest
    if not (src / "cycles.jsonl").is_file():
        raise UsageError(f"{src}: not a run folder (no cycles.jsonl)")
    try:
        report = rebuild_report(src)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    data = load_run(src)
    print(format_table3(data.metrics))
    print(f"report: {report}")
    if args.rosbag2:
        try:
            bag = export_rosbag2(src, Path(args.rosbag2), namespace=args.rosbag2_namespace,
                                 storage=args.rosbag2_storage)
        except RosbagError as exc:
            raise UsageError(str(exc)) from None
        total = sum(bag.counts.values())
        print(f"rosbag2: {bag.path} ({bag.storage}, types from {bag.typestore}, {total} messages: "
              + ", ".join(f"{topic} {n}" for topic, n in bag.counts.items()) + ")")
    return 0


def add_report_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register `p2dx report`."""
    rep = sub.add_parser("report", help="rebuild Table 3 and plots from a run folder or .mcap")
    rep.add_argument("run", help="run folder or FILE.mcap")
    rep.add_argument("--out", help="folder to rebuild an .mcap into")
    rep.add_argument("--rosbag2", metavar="DIR",
                     help="also export the run as a ROS 2 bag folder (needs the ros extra)")
    rep.add_argument("--rosbag2-namespace", default="/RosAria", metavar="NS",
                     help="namespace of the bag's topics (default /RosAria, as RosAria publishes)")
    rep.add_argument("--rosbag2-storage", choices=("mcap", "sqlite3"), default="mcap",
                     help="rosbag2 storage plugin (default mcap, ROS 2 Jazzy's default)")
    rep.set_defaults(func=cmd_report)
