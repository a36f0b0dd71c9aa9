"""The `p2dx` command: parser and dispatch; every user mistake ends in one line and exit 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from p2dx_bridge.errors import ConnectError, LinkLost, PortOpenError, TransportError, UnknownRobotType

from fusion_runtime.cli_errors import UsageError
from fusion_runtime.telemetry_schema import TelemetryError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="p2dx", description="Pioneer 2DX driver, emulator and fusion runtime")
    sub = parser.add_subparsers(dest="command", required=True)
    from fusion_runtime.cli_robot import add_robot_parsers
    from fusion_runtime.cli_sim import add_sim_parser

    add_sim_parser(sub)
    add_robot_parsers(sub)
    try:
        from fusion_runtime.cli_run import add_run_parsers
    except ImportError:  # pragma: no cover - during bring-up
        pass
    else:
        add_run_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UsageError as exc:
        print(f"p2dx {args.command}: {exc}", file=sys.stderr)
        return 2
    except PortOpenError as exc:
        print(f"p2dx {args.command}: {exc}", file=sys.stderr)
        return 2
    except TransportError as exc:  # the link failed while in use
        print(f"p2dx {args.command}: link failed: {exc}", file=sys.stderr)
        return 1
    except UnknownRobotType as exc:
        print(f"p2dx {args.command}: {exc}", file=sys.stderr)
        return 2
    except TelemetryError as exc:
        print(f"p2dx {args.command}: telemetry: {exc}", file=sys.stderr)
        return 2
    except ConnectError as exc:
        print(f"p2dx {args.command}: {exc}", file=sys.stderr)
        return 1
    except LinkLost as exc:
        print(f"p2dx {args.command}: link lost: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"p2dx {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
