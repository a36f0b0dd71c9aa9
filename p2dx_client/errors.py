"""The errors of the client: the service could not be reached, did not answer, or said no.

Exceptions::

    ClientError                          base of everything p2dx_client raises
    ├── NoReply(ClientError, TimeoutError) nobody answered on a key within the timeout
    ├── Refused(ClientError)             the service answered no: an error reply, or a reply
    │                                    with accepted/ok false (``kind``, ``reason``)
    └── BadReply(ClientError)            an answer that is not the key's reply model
"""

from __future__ import annotations

from pydantic import BaseModel

__all__ = ["ClientError", "NoReply", "Refused", "BadReply"]


class ClientError(Exception):
    """Base of every error raised by the client (session, queries, replies)."""


class NoReply(ClientError, TimeoutError):
    """Nobody answered on ``key`` within ``timeout_s`` seconds (no service, another robot name,
    or a service too busy to answer). ``what`` says what was awaited (default "answer")."""

    def __init__(self, key: str, timeout_s: float, what: str = "answer") -> None:
        super().__init__(f"no {what} from {key} within {timeout_s:g} s")
        self.key = key
        self.timeout_s = timeout_s
        self.what = what


class Refused(ClientError):
    """The service did not take a request. ``kind``: the ErrorReply's kind (``schema``,
    ``unknown_goal``, ``active``, ``busy``, ``closing``, ...) or ``refused`` for a reply with
    ``accepted``/``ok`` false; ``reason``: the service's words; ``reply``: that reply model, if
    the refusal came as one."""

    def __init__(self, key: str, kind: str, reason: str, reply: BaseModel | None = None) -> None:
        super().__init__(f"{key}: {kind}: {reason}" if kind != "refused" else f"{key}: {reason}")
        self.key = key
        self.kind = kind
        self.reason = reason
        self.reply = reply


class BadReply(ClientError):
    """An answer on ``key`` that does not validate as the key's reply model (another version of
    the service?); the message names the first field at fault."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: invalid reply: {reason}")
        self.key = key
        self.reason = reason
