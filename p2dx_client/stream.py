"""Streams of received payloads: a bounded queue between a subscriber and its reader.

The subscriber's callback pushes; when the queue is full the oldest payload is dropped (and
counted), so a slow reader sees the newest data and never blocks Zenoh. A payload that is
not the key's model is counted as ``invalid`` and not queued.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from types import TracebackType
from typing import Generic, TypeVar

import zenoh
from pydantic import BaseModel

from p2dx_client.errors import BadReply, ClientError
from p2dx_client.query import parse

__all__ = ["Stream", "subscribe"]

T = TypeVar("T")
M = TypeVar("M", bound=BaseModel)


class Stream(Generic[T]):
    """A closable iterator over payloads, fed by :meth:`push` from another thread.

    capacity: payloads kept before the oldest is dropped; on_close: called once by
    :meth:`close` (e.g. to undeclare the subscriber feeding it). Iteration blocks until the
    next payload and ends when the stream is closed and empty.
    """

    def __init__(self, capacity: int = 16, on_close: Callable[[], None] | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"stream capacity must be >= 1, got {capacity}")
        self._items: deque[T] = deque(maxlen=capacity)
        self._cond = threading.Condition()
        self._on_close = on_close
        self._closed = False
        self.dropped = 0  # payloads pushed out by newer ones
        self.invalid = 0  # payloads that were not the key's model

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed

    def push(self, item: T) -> None:
        """Queue ``item`` (dropping the oldest when full); ignored once closed."""
        with self._cond:
            if self._closed:
                return
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(item)
            self._cond.notify_all()

    def note_invalid(self) -> None:
        """Count one received payload that could not be parsed."""
        with self._cond:
            self.invalid += 1

    def get(self, timeout_s: float | None = None) -> T | None:
        """The next payload, waiting up to ``timeout_s`` seconds (None: until one arrives or
        the stream closes); None at the timeout or once closed and empty."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while not self._items:
                if self._closed:
                    return None
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0.0:
                    return None
                self._cond.wait(left)
            return self._items.popleft()

    def latest(self) -> T | None:
        """The newest queued payload, discarding the older ones; None when none is queued."""
        with self._cond:
            if not self._items:
                return None
            item = self._items.pop()
            self._items.clear()
            return item

    def close(self) -> None:
        """Stop the stream: run ``on_close`` once and wake every reader. Idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        if self._on_close is not None:
            self._on_close()

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        item = self.get()
        if item is None:
            raise StopIteration
        return item

    def __enter__(self) -> Stream[T]:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def subscribe(session: zenoh.Session, key: str, model: type[M], capacity: int = 16,
              on_close: Callable[[], None] | None = None) -> Stream[M]:
    """A Stream of the ``model`` payloads published on ``key``; closing it undeclares the
    subscriber, then calls ``on_close``. Raises ClientError when the session cannot
    subscribe (closed)."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            stream.push(parse(model, key, sample.payload.to_bytes()))
        except BadReply:
            stream.note_invalid()

    def undeclare() -> None:
        subscriber.undeclare()
        if on_close is not None:
            on_close()

    stream: Stream[M] = Stream(capacity, undeclare)
    try:
        subscriber = session.declare_subscriber(key, on_sample)
    except zenoh.ZError as exc:
        raise ClientError(f"cannot subscribe to {key}: {exc}") from exc
    return stream
