"""Suite-wide fixtures: no thread of ours outlives its test."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Fail a test that leaves a non-daemon-exempt thread of ours running."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        extra = [t for t in threading.enumerate() if t not in before and t.is_alive()
                 and t.name.startswith(("emulator", "telemetry", "run-folder"))]
        if not extra:
            return
        time.sleep(0.05)
    raise AssertionError(f"threads leaked: {[t.name for t in extra]}")
