"""`--foxglove [HOST:]PORT`: loopback 8765 unless told otherwise."""

from __future__ import annotations

import pytest

from fusion_runtime.telemetry.foxglove import parse_foxglove_address


@pytest.mark.parametrize(("text", "want"), [
    (None, ("127.0.0.1", 8765)),
    ("", ("127.0.0.1", 8765)),
    ("9000", ("127.0.0.1", 9000)),
    ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("localhost", ("localhost", 8765)),
    ("[::1]:9001", ("::1", 9001)),
    (":0", ("127.0.0.1", 0)),
])
def test_addresses(text: str | None, want: tuple[str, int]) -> None:
    assert parse_foxglove_address(text) == want


@pytest.mark.parametrize("text", ["host:port", "1.2.3.4:70000", "a:-1"])
def test_bad_addresses(text: str) -> None:
    with pytest.raises(ValueError):
        parse_foxglove_address(text)
