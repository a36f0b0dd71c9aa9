"""The client's Zenoh session: client mode, connect to ``p2dx serve``, no multicast, no listen.

Rules: without a file, the session is a Zenoh client of ``connect`` (default
``tcp/127.0.0.1:7447``, where ``p2dx serve`` listens) with multicast scouting off. With a
standard Zenoh JSON5 file the file decides, except that ``connect`` replaces its endpoints
when given, the mode is ``client`` unless the file names one, and multicast scouting is off
unless the file mentions ``multicast``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path

import zenoh

from p2dx_client.errors import ClientError

__all__ = ["DEFAULT_CONNECT", "client_config", "open_client"]

#: where ``p2dx serve`` listens by default
DEFAULT_CONNECT = ("tcp/127.0.0.1:7447",)

# Zenoh's messages end with the Rust source location: " at /root/.cargo/...rs:447."
_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?\s*$")


def _clean(exc: BaseException) -> str:
    return _RUST_LOCATION.sub("", str(exc)).strip()


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ClientError(f"Zenoh config {key} = {value!r} rejected: {_clean(exc)}") from exc


def client_config(connect: Sequence[str] | None = None,
                  config_file: str | Path | None = None) -> zenoh.Config:
    """The zenoh.Config of a client of ``connect`` (endpoints such as ``tcp/HOST:PORT``) or of
    ``config_file`` (see the module docstring for which wins).

    Raises ClientError naming the file when it is missing or invalid, or the rejected value.
    """
    if config_file is None:
        config = zenoh.Config()
        text = ""
    else:
        path = Path(config_file)
        if not path.is_file():
            raise ClientError(f"Zenoh config file {path} does not exist")
        try:
            config = zenoh.Config.from_file(path)
        except zenoh.ZError as exc:
            raise ClientError(f"Zenoh config file {path}: {_clean(exc)}") from exc
        text = path.read_text(encoding="utf-8", errors="replace")
    if config_file is None or re.search(r"\bmode\b", text) is None:
        _insert(config, "mode", "client")
    if connect is not None or config_file is None:
        _insert(config, "connect/endpoints", list(DEFAULT_CONNECT if connect is None else connect))
    if "multicast" not in text:
        _insert(config, "scouting/multicast/enabled", False)
    return config


def open_client(connect: Sequence[str] | None = None,
                config_file: str | Path | None = None) -> zenoh.Session:
    """Open the client's Zenoh session (arguments as :func:`client_config`).

    Raises ClientError naming the endpoints (or the file) when the session cannot be opened,
    e.g. nothing listens there: a Zenoh client gives up at once when no endpoint answers.
    """
    config = client_config(connect, config_file)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = (", ".join(connect if connect is not None else DEFAULT_CONNECT)
                 if connect is not None or config_file is None else f"the endpoints of {config_file}")
        raise ClientError(f"cannot connect to {where}: {_clean(exc)}") from exc
