"""Where a batch of independent calls runs: in this process, on local worker processes, or on a
Dask cluster (an existing one, or a ``LocalCluster`` started for the batch).

Every executor maps the same picklable function over the same items and yields each result as
it finishes, with its index and the wall time the call took on its worker. The executors know
nothing of what the function does; results are put back in item order by the caller.

Dask (``dask[distributed]``, the ``bench`` extra) is imported only when a Dask executor is opened.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

__all__ = ["Done", "Executor", "ExecutorError", "SerialExecutor", "ProcessExecutor",
           "DaskExecutor", "LOCAL_CLUSTER", "open_executor", "timed_call", "add_executor_arguments"]

T = TypeVar("T")
R = TypeVar("R")

#: the ``--dask`` value that starts a LocalCluster instead of connecting to a scheduler.
LOCAL_CLUSTER = "local"


class ExecutorError(RuntimeError):
    """An executor that cannot be opened (Dask missing, scheduler unreachable); user-facing text."""


@dataclass(frozen=True, slots=True)
class Done(Generic[R]):
    """One finished call: the item's index, the function's result, and its wall time (s)."""

    index: int
    result: R
    wall_s: float


def timed_call(fn: Callable[[T], R], item: T) -> tuple[R, float]:
    """``fn(item)`` and the wall time it took (s, ``time.perf_counter``)."""
    t0 = time.perf_counter()
    result = fn(item)
    return result, time.perf_counter() - t0


@dataclass(frozen=True, slots=True)
class _IndexedCall(Generic[T, R]):
    """Picklable ``(index, item) -> Done`` around a module-level function (for process pools)."""

    fn: Callable[[T], R]

    def __call__(self, job: tuple[int, T]) -> Done[R]:
        result, wall_s = timed_call(self.fn, job[1])
        return Done(job[0], result, wall_s)


class Executor(Protocol):
    """Runs ``fn`` over ``items`` and yields each :class:`Done` as it finishes (any order)."""

    name: str  # serial | processes | dask
    workers: int  # calls that can run at once
    address: str | None  # the Dask scheduler, else None

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[Done[R]]: ...


@dataclass(slots=True)
class SerialExecutor:
    """Every call in this process, one after the other."""

    name: str = "serial"
    workers: int = 1
    address: str | None = None

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[Done[R]]:
        call = _IndexedCall(fn)
        for job in enumerate(items):
            yield call(job)


@dataclass(slots=True)
class ProcessExecutor:
    """``workers`` spawned local processes (a fresh interpreter each, renewed after
    ``max_tasks_per_child`` chunks), handed ``chunksize`` consecutive calls at a time.

    A spawned worker pays about a second to import the runtime, and the suite's caches (a
    random office's map, its ideal route) live in the worker: a chunk of one office's missions
    builds that office once."""

    workers: int
    name: str = "processes"
    address: str | None = None
    max_tasks_per_child: int = 200
    chunksize: int = 1

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[Done[R]]:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(self.workers, maxtasksperchild=self.max_tasks_per_child) as pool:
            yield from pool.imap_unordered(_IndexedCall(fn), enumerate(items),
                                           chunksize=self.chunksize)


@dataclass(slots=True)
class DaskExecutor:
    """Calls as Dask tasks through ``client`` (a ``distributed.Client``); a task whose worker
    died is retried once on another worker."""

    client: Any
    workers: int
    address: str | None
    name: str = "dask"

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[Done[R]]:
        from distributed import as_completed

        # pure=False: equal items are still separate tasks (nothing cached by key).
        futures = self.client.map(timed_call, [fn] * len(items), list(items), pure=False, retries=1)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            result, wall_s = fut.result()
            yield Done(index[fut.key], result, wall_s)
            fut.release()


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ExecutorError("--dask needs dask.distributed: pip install 'dask[distributed]' "
                            "(or the bench extra, pip install -e '.[bench]')") from None
    return distributed


@contextmanager
def _dask(address: str, jobs: int | None, connect_timeout_s: float) -> Iterator[DaskExecutor]:
    distributed = _import_distributed()
    if address == LOCAL_CLUSTER:
        n = jobs or os.cpu_count() or 1
        # One single-threaded worker process per core, on the loopback only, no dashboard.
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None) as cluster, \
                distributed.Client(cluster) as client:
            yield DaskExecutor(client, n, str(cluster.scheduler_address))
        return
    try:
        client = distributed.Client(address, timeout=f"{connect_timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ExecutorError(f"--dask {address}: cannot reach the Dask scheduler ({exc})") from None
    with client:
        threads = sum(client.nthreads().values())
        if threads < 1:
            raise ExecutorError(f"--dask {address}: the scheduler has no workers")
        yield DaskExecutor(client, threads, address)


@contextmanager
def open_executor(jobs: int | None = None, dask: str | None = None,
                  connect_timeout_s: float = 10.0, chunksize: int = 1) -> Iterator[Executor]:
    """The executor for ``--jobs``/``--dask``: Dask when ``dask`` is given (``"local"`` starts a
    LocalCluster of ``jobs`` workers, default one per core; an address such as
    ``tcp://host:8786`` connects to a running scheduler and ignores ``jobs``), else processes
    for ``jobs`` > 1 (None: one per core; ``chunksize`` consecutive calls per hand-out), else
    serial. Raises :class:`ExecutorError` if Dask
    is missing or the scheduler does not answer within ``connect_timeout_s`` (s)."""
    if dask is not None:
        with _dask(dask, jobs, connect_timeout_s) as ex:
            yield ex
        return
    n = jobs if jobs is not None else (os.cpu_count() or 1)
    yield ProcessExecutor(n, chunksize=chunksize) if n > 1 else SerialExecutor()


def add_executor_arguments(parser: argparse.ArgumentParser, what: str = "") -> None:
    """Add ``--jobs N`` and ``--dask ADDRESS|local`` (``what`` prefixes their help, e.g. the
    name of the part of a command they apply to)."""
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help=f"{what}local worker processes, or the LocalCluster's workers with "
                             "--dask local (default: one per core; 1 runs serially in this process)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help=f"{what}run on a Dask cluster: a scheduler address (tcp://host:8786), "
                             "or 'local' to start a LocalCluster on 127.0.0.1 (needs "
                             "dask[distributed], the bench extra)")
