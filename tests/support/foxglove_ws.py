"""A minimal Foxglove WebSocket protocol client for tests (the ``websockets`` package): receive
the advertised channels, subscribe, and collect raw message payloads per topic."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
_MESSAGE_DATA = 0x01


@dataclass
class Capture:
    """What a client saw: advertised channels by topic and (log time ns, payload) per topic."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)


async def _capture(url: str, topics: set[str] | None, duration_s: float,
                   connect_timeout_s: float) -> Capture:
    import websockets

    deadline = time.monotonic() + connect_timeout_s
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)  # type: ignore[arg-type]
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    cap = Capture(subprotocol=ws.subprotocol)
    by_sub: dict[int, str] = {}
    next_sub = 1
    end = time.monotonic() + duration_s
    try:
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                msg = await asyncio.wait_for(ws.recv(), left)
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(msg, str):
                data = json.loads(msg)
                if data.get("op") == "serverInfo":
                    cap.server_info = data
                elif data.get("op") == "advertise":
                    subs = []
                    for ch in data["channels"]:
                        cap.channels[ch["topic"]] = ch
                        if topics is None or ch["topic"] in topics:
                            by_sub[next_sub] = ch["topic"]
                            subs.append({"id": next_sub, "channelId": ch["id"]})
                            next_sub += 1
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg and msg[0] == _MESSAGE_DATA:
                sub, ts = struct.unpack_from("<IQ", msg, 1)
                topic = by_sub.get(sub)
                if topic is not None:
                    cap.messages.setdefault(topic, []).append((ts, bytes(msg[13:])))
    finally:
        await ws.close()
    return cap


def capture(url: str, topics: set[str] | None = None, duration_s: float = 5.0,
            connect_timeout_s: float = 30.0) -> Capture:
    """Connect (retrying until the server is up), subscribe to ``topics`` (None = all) and
    collect for ``duration_s`` or until the server goes away."""
    return asyncio.run(_capture(url, topics, duration_s, connect_timeout_s))
