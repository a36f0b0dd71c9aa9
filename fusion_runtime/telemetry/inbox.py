"""The loop side of a listener that works on its own thread: enqueue, never block (or, for a
loop with no wall clock to keep, wait), count drops."""

from __future__ import annotations

import logging
import queue
import threading

from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    NavFeedbackSample,
    NavResultSample,
    StateSample,
)

__all__ = ["QueuedListener", "STOP"]

_log = logging.getLogger(__name__)

STOP = object()  # put on the queue last: the worker ends when it takes it

# A lossless listener waits this long (wall s) for room in its queue before it drops a record:
# long enough for any worker that is alive, short enough that a dead one cannot hang the loop.
_LOSSLESS_WAIT_S = 10.0


class QueuedListener:
    """Puts each state, cycle and command record on a bounded queue for a worker thread.

    A full queue drops the record and counts it in :attr:`dropped`, so the control loop never
    waits for the listener. With ``lossless`` the loop waits for room instead (up to 10 s, then
    it drops and counts): for a loop that keeps no wall-clock pace, such as one in lockstep with
    an emulator, where waiting only slows the run and a recording should hold every record.
    Subclasses create ``_queue`` and the worker that drains it, and set ``_closed`` when they
    stop taking records.
    """

    def __init__(self, queue_size: int, lossless: bool = False) -> None:
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_size)
        self._dropped = 0
        self._closed = False
        self.lossless = lossless

    @property
    def dropped(self) -> int:
        """Records dropped because the queue was full."""
        return self._dropped

    def _stop_worker(self, worker: threading.Thread, timeout_s: float, what: str) -> bool:
        """Stop taking records, queue :data:`STOP` behind what is queued and wait up to
        ``timeout_s`` for ``worker``. False when already closed (close is idempotent)."""
        if self._closed:
            return False
        self._closed = True
        try:
            self._queue.put(STOP, timeout=timeout_s)
        except queue.Full:
            _log.warning("%s queue still full at close; stopping anyway", what)
        worker.join(timeout_s)
        return True

    def _put(self, item: object, keep: bool = False) -> None:
        if self._closed:
            return
        try:
            if self.lossless or keep:
                self._queue.put(item, timeout=_LOSSLESS_WAIT_S)
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self._dropped += 1

    def on_state(self, sample: StateSample) -> None:
        """Queue a state sample (every SIP)."""
        self._put(sample)

    def on_cycle(self, record: CycleRecord) -> None:
        """Queue a cycle record."""
        self._put(record)

    def on_command(self, sample: CommandSample) -> None:
        """Queue the command sent this cycle."""
        self._put(sample)

    def on_nav_feedback(self, sample: NavFeedbackSample) -> None:
        """Queue a navigation goal's feedback (every cycle of a goal)."""
        self._put(sample)

    def on_nav_result(self, sample: NavResultSample) -> None:
        """Queue a goal's result; it waits for room rather than drop (one result per goal)."""
        self._put(sample, keep=True)
