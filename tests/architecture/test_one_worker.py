"""One queued worker: every listener that works on its own thread is a QueuedWorker, and the
base keeps its promises (never blocks the producer, counts drops, takes what was queued
before STOP, survives a failing item)."""

from __future__ import annotations

import re
import threading

from p2dx_records.inbox import Inbox
from p2dx_records.worker import IDLE, QueuedWorker
from tests.support.imports import project_modules


class _Slow(QueuedWorker):
    def __init__(self) -> None:
        super().__init__(2, "test-worker")
        self.gate = threading.Event()
        self.taken: list[object] = []
        self.start_worker()

    def take(self, item: object) -> None:
        self.gate.wait(5.0)
        if item == "bad":
            raise ValueError("a bad item")
        self.taken.append(item)


def test_a_full_queue_drops_and_counts_and_stop_takes_what_was_queued() -> None:
    w = _Slow()
    results = [w.put(i) for i in range(10)]  # the worker holds one, two wait: the rest drop
    assert results.count(False) == w.dropped >= 7
    w.put("bad")
    w.gate.set()
    assert w.stop_worker(5.0) and not w.stop_worker(5.0)
    assert w.taken == [i for i, ok in enumerate(results) if ok]
    assert w.put("late") is False


def test_an_idle_worker_is_called_with_idle() -> None:
    seen = threading.Event()

    class Ticker(QueuedWorker):
        def wait_s(self) -> float:
            return 0.01

        def take(self, item: object) -> None:
            if item is IDLE:
                seen.set()

    t = Ticker(4, "ticker")
    t.start_worker()
    assert seen.wait(5.0)
    t.stop_worker(2.0)


def test_no_module_writes_its_own_worker_loop() -> None:
    own = [name for name, path in project_modules().items()
           if name.startswith(("fusion_runtime", "sim_device", "p2dx_"))
           and name != "p2dx_records.worker"
           and re.search(r"while True:\s*\n\s*(try:\s*\n\s*)?item = self\._queue\.get",
                         path.read_text(encoding="utf-8"))]
    assert own == [], f"worker loops outside p2dx_records.worker: {own}"


def test_an_inbox_holds_up_to_its_limit_and_counts_refusals_by_kind() -> None:
    box: Inbox[int] = Inbox(2)
    assert box.push(1) and box.push(2) and not box.push(3)
    assert box.refuse("busy") == 1 and box.refuse("busy") == 2 and box.refuse("schema") == 1
    assert box.rejected == {"busy": 2, "schema": 1} and box.rejected_total == 3
    assert box.drain() == [1, 2] and box.drain() == []
    box.close()
    assert not box.push(4) and box.drain() == []


def test_no_module_keeps_its_own_request_inbox() -> None:
    own = [name for name, path in project_modules().items()
           if name.startswith(("fusion_runtime", "sim_device", "p2dx_"))
           and re.search(r"self\._inbox\s*(:[^=]*)?=\s*deque", path.read_text(encoding="utf-8"))]
    assert own == [], f"request inboxes outside p2dx_records.inbox: {own}"
