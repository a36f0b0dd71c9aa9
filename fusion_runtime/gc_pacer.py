"""Garbage collection at the control loop's safe point, never in the middle of a cycle.

CPython collects whenever allocations pass a threshold, in whatever thread allocated last. With
telemetry and recording on, the worker threads allocate a lot (payload models, JSON), so a
collection of the older generations could start just as a SIP arrived and hold the GIL for
milliseconds while the loop waited to compute its command. :class:`CollectorPacer` turns the
automatic collector off for the mission and runs the same generational collections from the
loop, right after each cycle's command has gone out, where a pause costs the robot nothing
(the next SIP is a cycle away).
"""

from __future__ import annotations

import gc

__all__ = ["CollectorPacer"]


class CollectorPacer:
    """Owns the collector while a mission runs: ``start`` (freeze what exists, stop automatic
    collection), ``tick`` after each command, ``stop`` to give it back.

    ``tick`` follows CPython's own thresholds (``gc.get_threshold()``): a young collection once
    ``threshold0`` allocations are pending, the middle generation every ``threshold1`` young
    collections and a full one every ``threshold2`` middle ones, so the work done is what the
    automatic collector would have done, only at a known time.
    """

    __slots__ = ("_was_enabled", "_young", "_middle", "_thresholds", "collections")

    def __init__(self) -> None:
        self._was_enabled = False
        self._young = 0
        self._middle = 0
        self._thresholds = gc.get_threshold()
        self.collections = [0, 0, 0]  # collections run by tick(), per generation

    def start(self) -> None:
        """Freeze the setup objects (they live for the whole mission) and stop automatic
        collection. Idempotent while started."""
        gc.freeze()
        self._was_enabled = gc.isenabled() or self._was_enabled
        gc.disable()
        self._thresholds = gc.get_threshold()

    def tick(self) -> None:
        """Run the collection that is due, if any (call after the cycle's command)."""
        t0, t1, t2 = self._thresholds
        if t0 <= 0 or gc.get_count()[0] < t0:
            return
        self._young += 1
        generation = 0
        if self._young >= t1:
            self._young = 0
            self._middle += 1
            generation = 1
            if self._middle >= t2:
                self._middle = 0
                generation = 2
        gc.collect(generation)
        self.collections[generation] += 1

    def stop(self) -> None:
        """Unfreeze what ``start`` froze (a process that runs many missions, such as a suite
        worker, must be able to free each one's objects) and give automatic collection back
        if it was on before ``start``."""
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self._was_enabled = False
