"""Fixtures of the client tests: a fake service on a free port, a client session to it, and
a check that no thread (Zenoh callback threads included) outlives its test."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
import zenoh

from tests.client.fake_service import FakeService, client_session
from tests.support.emulated import wait_for


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    leaked = lambda: [t.name for t in threading.enumerate() if t not in before]  # noqa: E731
    assert wait_for(lambda: not leaked(), timeout=3.0), f"threads leaked: {leaked()}"


@pytest.fixture
def service() -> Iterator[FakeService]:
    fake = FakeService()
    try:
        yield fake
    finally:
        fake.close()


@pytest.fixture
def session(service: FakeService) -> Iterator[zenoh.Session]:
    client = client_session(service.endpoint)
    try:
        yield client
    finally:
        client.close()
