"""The interop suite (``make interop``): every test here is marked ``interop``, which the
default run deselects; without the ARIA / AMRISim builds the tests skip and say why."""

from collections.abc import Iterator

import pytest

from tests.support.interop import stop_display


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark everything collected under tests/interop as interop."""
    for item in items:
        if "/interop/" in str(item.path):
            item.add_marker(pytest.mark.interop)


@pytest.fixture(scope="session", autouse=True)
def _xvfb_ends_with_the_session() -> Iterator[None]:
    yield
    stop_display()
