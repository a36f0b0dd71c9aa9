"""Requests that arrive on other threads (Zenoh callbacks, a ROS executor) for a loop that
drains them once per cycle: a bounded, thread-safe queue with the count of what was refused,
by kind. The loop's side never waits on a callback for longer than one short lock."""

from __future__ import annotations

import threading
from collections import deque
from typing import Generic, TypeVar

__all__ = ["Inbox"]

T = TypeVar("T")


class Inbox(Generic[T]):
    """At most ``limit`` items held for the loop; refusals counted by kind."""

    def __init__(self, limit: int) -> None:
        self._items: deque[T] = deque()
        self._limit = limit
        self._lock = threading.Lock()
        self._rejected: dict[str, int] = {}
        self._closed = False

    def push(self, item: T) -> bool:
        """Hold ``item`` for the loop; False (nothing held) when full or closed."""
        with self._lock:
            if self._closed or len(self._items) >= self._limit:
                return False
            self._items.append(item)
            return True

    def drain(self) -> list[T]:
        """Everything held since the last call, oldest first."""
        if not self._items:  # a read of the length needs no lock: the common empty case
            return []
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    def refuse(self, kind: str) -> int:
        """Count one refusal of ``kind``; the count of that kind so far (1 = the first)."""
        with self._lock:
            n = self._rejected.get(kind, 0) + 1
            self._rejected[kind] = n
            return n

    @property
    def rejected(self) -> dict[str, int]:
        """Refusals by kind."""
        with self._lock:
            return dict(self._rejected)

    @property
    def rejected_total(self) -> int:
        """All refusals."""
        with self._lock:
            return sum(self._rejected.values())

    def close(self) -> None:
        """Take nothing more (pushes are refused)."""
        with self._lock:
            self._closed = True
