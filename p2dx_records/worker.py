"""A bounded queue and the one thread that drains it: how every listener that does slow work
(publishing, writing files, building viewer messages) stays off the control loop's path.

Theory of operation: the producer (the control loop, the emulator) only calls :meth:`put`,
one ``put_nowait``: a full queue drops the item and counts it in ``dropped``, so the producer
never waits. A producer that keeps no wall-clock pace (a lockstep run) may set ``lossless``,
or pass ``keep`` for an item that must not be lost (a goal's result): the put then waits for
room, up to 10 s (a live worker frees room long before; a dead one cannot hang the producer).
The worker takes each item and hands it to :meth:`take` (a subclass's work); with an idle
period it also calls ``take(IDLE)`` when nothing came for that long. :meth:`stop_worker` puts
:data:`STOP` behind what is queued, so everything queued before it is taken, then joins. An
exception from ``take`` is logged once per worker and the worker goes on.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
from collections.abc import Callable

__all__ = ["QueuedWorker", "STOP", "IDLE", "SWITCH_INTERVAL_S"]

_log = logging.getLogger(__name__)

STOP = object()  # put on the queue last: the worker ends when it takes it
IDLE = object()  # what ``take`` gets when the idle period passed with nothing queued

# A worker thread must hand the GIL back within half a millisecond when the producer (a
# control loop with a SIP waiting) wants it, not after CPython's default 5 ms slice.
SWITCH_INTERVAL_S = 0.0005

# How long a lossless or kept put waits for room (wall s): long enough for any live worker,
# short enough that a dead one cannot hang the producer.
_KEEP_WAIT_S = 10.0


class QueuedWorker:
    """A bounded queue (``queue_size`` items) drained by one daemon thread named ``name``.

    Subclasses implement :meth:`take`, may override :meth:`wait_s` (the worker's wait for the
    next item, s; None = no idle calls) and `at_stop` (last work on the worker thread
    after STOP), and call :meth:`start_worker` once they are ready.
    """

    def __init__(self, queue_size: int, name: str, *, lossless: bool = False) -> None:
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_size)
        self._dropped = 0
        self._closed = False
        self._take_errors = 0
        self.lossless = lossless
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)

    @property
    def dropped(self) -> int:
        """Items dropped because the queue was full."""
        return self._dropped

    def start_worker(self) -> None:
        """Start the worker thread (once the subclass is set up), with the process's thread
        switch interval at most SWITCH_INTERVAL_S so the worker never keeps the producer
        waiting for the GIL for long."""
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._thread.start()

    def put(self, item: object, keep: bool = False) -> bool:
        """Queue ``item`` without waiting (or, lossless or ``keep``, waiting for room up to
        10 s); False when it was dropped (full, or the worker is stopping)."""
        if self._closed:
            return False
        try:
            if self.lossless or keep:
                self._queue.put(item, timeout=_KEEP_WAIT_S)
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self._dropped += 1
            return False
        return True

    def nudge(self, item: object) -> None:
        """Queue ``item`` if there is room, else forget it: neither counted nor waited for
        (a wake-up for a worker that is busy anyway)."""
        if self._closed:
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            pass

    def take(self, item: object) -> None:
        """The worker's work on one item (or on :data:`IDLE`)."""
        raise NotImplementedError

    def wait_s(self) -> float | None:
        """How long the worker waits for an item before ``take(IDLE)`` (s); None: forever."""
        return None

    def at_stop(self) -> None:
        """Last work on the worker thread once STOP came (nothing by default)."""

    def _work(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=self.wait_s())
            except queue.Empty:
                item = IDLE
            if item is STOP:
                self._guarded(self.at_stop)
                return
            self._guarded(self.take, item)

    def _guarded(self, fn: Callable[..., None], *args: object) -> None:
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - one bad item must not end the worker
            self._take_errors += 1
            if self._take_errors == 1:
                _log.exception("%s: an item failed (logged once)", self._thread.name)

    def stop_worker(self, timeout_s: float = 2.0) -> bool:
        """Stop taking items, queue :data:`STOP` behind what is queued and wait up to
        ``timeout_s`` for the worker. False when already stopped (idempotent)."""
        if self._closed:
            return False
        self._closed = True
        try:
            self._queue.put(STOP, timeout=timeout_s)
        except queue.Full:
            _log.warning("%s: queue still full at close; stopping anyway", self._thread.name)
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        return True
