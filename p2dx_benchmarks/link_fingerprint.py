"""A fingerprint of every byte that crosses the batch link: the office and random offices with
every fusion method, then fault mixes for a few seeds. Two trees (or one tree with its
``P2DX_PYTHON_*`` switches) that print the same fingerprint sent and received the same bytes in
the same order, so a change meant only to be faster can be checked to change nothing else.

    python -m p2dx_benchmarks.link_fingerprint                 # office + 2 random offices, 5 mixes x 2 seeds
    P2DX_PYTHON_EMULATOR=1 python -m p2dx_benchmarks.link_fingerprint
    python -m p2dx_benchmarks.link_fingerprint --offices 5 --seeds 3 --mixes 8

The fingerprint is a BLAKE2b digest (8 bytes, hex) over each read and write of the driver's
side of the link, in order, tagged R or W, and the row each suite mission reports.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from p2dx_benchmarks import faults
from p2dx_benchmarks.suite_mission import MissionSpec, Scenario, run_one
from sim_device.batch import BatchLink

__all__ = ["link_fingerprint", "main"]

METHODS = ("dif", "weighted", "winner", "mean", "priority")


@contextmanager
def _hashing(digest: Any) -> Iterator[None]:
    """Every BatchLink read and write goes into ``digest`` while the block runs."""
    read, write = BatchLink.read, BatchLink.write

    def hashed_read(self: BatchLink, timeout_s: float = 0.05) -> bytes:
        data = read(self, timeout_s)
        digest.update(b"R")
        digest.update(data)
        return data

    def hashed_write(self: BatchLink, data: bytes) -> None:
        digest.update(b"W")
        digest.update(bytes(data))
        write(self, data)

    BatchLink.read, BatchLink.write = hashed_read, hashed_write  # type: ignore[method-assign]
    try:
        yield
    finally:
        BatchLink.read, BatchLink.write = read, write  # type: ignore[method-assign]


def link_fingerprint(offices: int = 2, seeds: int = 2, mixes: int = 5) -> str:
    """The fingerprint of the office and ``offices`` random offices with every method, then
    the first ``mixes`` fault mixes (p2dx_benchmarks.faults.MIXES) for seeds 0..``seeds``-1."""
    digest = hashlib.blake2b(digest_size=8)
    scenarios = [Scenario("office", 0, False)]
    scenarios += [Scenario(f"random_office_{s}", s, True) for s in range(offices)]
    with _hashing(digest):
        for scenario in scenarios:
            for method in METHODS:
                row = run_one(MissionSpec(scenario, method))
                digest.update(repr(sorted(row.items())).encode())
        with tempfile.TemporaryDirectory(prefix="p2dx-fingerprint-") as tmp:
            for mix in faults.MIXES[:mixes]:
                for seed in range(seeds):
                    faults.run_one(mix, seed, Path(tmp), link="batch", files=False)
    return digest.hexdigest()


def main(argv: Sequence[str] | None = None) -> int:
    """Print the fingerprint; 2 on bad options."""
    ap = argparse.ArgumentParser(prog="python -m p2dx_benchmarks.link_fingerprint",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--offices", type=int, default=2, help="random offices, seeds 0..N-1")
    ap.add_argument("--seeds", type=int, default=2, help="fault-mix seeds 0..N-1")
    ap.add_argument("--mixes", type=int, default=5,
                    help=f"the first N fault mixes (of {len(faults.MIXES)})")
    args = ap.parse_args(argv)
    for name in ("offices", "seeds", "mixes"):
        if getattr(args, name) < 0:
            ap.error(f"--{name}: must be >= 0, got {getattr(args, name)}")
    print(link_fingerprint(args.offices, args.seeds, args.mixes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
