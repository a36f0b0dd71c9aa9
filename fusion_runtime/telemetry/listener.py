"""The loop side of a listener that works on its own thread: enqueue, never block (or, for a
loop with no wall clock to keep, wait), count drops."""

from __future__ import annotations

from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    GridSample,
    NavFeedbackSample,
    NavResultSample,
    StateSample,
)
from p2dx_records.worker import STOP, QueuedWorker

__all__ = ["QueuedListener", "STOP"]



class QueuedListener(QueuedWorker):
    """A loop listener whose work runs on its own thread: each state, cycle, command, grid
    and navigation record is one ``put`` (p2dx_records.worker: never blocking the loop, dropping
    and counting when full; waiting instead when ``lossless``, for a loop that keeps no
    wall-clock pace, and always for a goal's result)."""

    def __init__(self, queue_size: int, lossless: bool = False, name: str = "listener") -> None:
        super().__init__(queue_size, name, lossless=lossless)

    def _put(self, item: object, keep: bool = False) -> None:
        self.put(item, keep)

    def on_state(self, sample: StateSample) -> None:
        """Queue a state sample (every SIP)."""
        self._put(sample)

    def on_cycle(self, record: CycleRecord) -> None:
        """Queue a cycle record."""
        self._put(record)

    def on_command(self, sample: CommandSample) -> None:
        """Queue the command sent this cycle."""
        self._put(sample)

    def on_grid(self, sample: GridSample) -> None:
        """Queue a sample of the sonar grid (about once a second)."""
        self._put(sample)

    def on_nav_feedback(self, sample: NavFeedbackSample) -> None:
        """Queue a navigation goal's feedback (every cycle of a goal)."""
        self._put(sample)

    def on_nav_result(self, sample: NavResultSample) -> None:
        """Queue a goal's result; it waits for room rather than drop (one result per goal)."""
        self._put(sample, keep=True)
