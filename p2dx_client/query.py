"""One request and its answer over a queryable: the reply model, or Refused, or NoReply."""

from __future__ import annotations

from typing import TypeVar

import zenoh
from pydantic import BaseModel

from p2dx_client.errors import BadReply, ClientError, NoReply, Refused
from p2dx_interface import ErrorReply, PayloadError, keys, validate_model

__all__ = ["ask", "parse"]

M = TypeVar("M", bound=BaseModel)

#: replies and samples larger than this are not parsed (bytes); a status with counters fits
MAX_REPLY_BYTES = 65536
#: what Zenoh itself answers (an error reply from no replier) when a query times out
ZENOH_TIMEOUT = b"Timeout"


def parse(model: type[M], key: str, data: bytes) -> M:
    """``data`` (JSON bytes received on ``key``) as ``model``; BadReply naming the field at
    fault otherwise."""
    try:
        value = validate_model(model, keys.key_suffix(key), data, max_payload_bytes=MAX_REPLY_BYTES)
    except PayloadError as exc:
        raise BadReply(key, f"{exc.kind}: {exc.reason}") from exc
    if not isinstance(value, model):  # validate_model returns what it was asked for
        raise BadReply(key, f"not a {model.__name__}")
    return value


def _refusal(key: str, error: zenoh.ReplyError) -> Refused:
    data = error.payload.to_bytes()
    try:
        reply = parse(ErrorReply, key, data)
    except BadReply:
        return Refused(key, "error", data[:200].decode("utf-8", "replace") or "(empty error reply)")
    return Refused(key, reply.kind, reply.reason, reply)


def ask(session: zenoh.Session, key: str, request: BaseModel, model: type[M],
        timeout_s: float) -> M:
    """Query ``key`` with ``request`` (sent as JSON) and return the first answer as ``model``.

    timeout_s: how long the service may take to answer (s). Raises NoReply when nobody
    answers in time (no queryable on the key ends the query at once), Refused for an error
    reply (ErrorReply's kind and reason), BadReply for an answer that is not ``model``, and
    ClientError when the session cannot send the query (closed).
    """
    payload = request.model_dump_json().encode()
    try:
        replies = session.get(key, payload=payload, timeout=timeout_s)
        for reply in replies:
            sample = reply.ok
            if sample is not None:
                return parse(model, key, sample.payload.to_bytes())
            error = reply.err
            if error is not None:
                if error.payload.to_bytes() == ZENOH_TIMEOUT:
                    break
                raise _refusal(key, error)
    except zenoh.ZError as exc:
        raise ClientError(f"cannot query {key}: {exc}") from exc
    raise NoReply(key, timeout_s)
