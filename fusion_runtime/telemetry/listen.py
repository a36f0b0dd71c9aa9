"""``p2dx listen``: subscribe to telemetry, validate each sample against its schema and print a
one-line view (or JSON lines); liveliness tokens are shown as ALIVE/GONE lines.
"""

from __future__ import annotations

import base64
import json
import math
import queue
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np
import zenoh

from fusion_runtime.telemetry.schema import (
    SCHEMAS,
    CommandPayload,
    FusionPayload,
    GoalInput,
    GridPayload,
    HealthPayload,
    PayloadError,
    StatePayload,
    StopInput,
    TelemetryError,
    key_suffix,
    validate_payload,
)
from fusion_runtime.telemetry.session import TelemetrySettings, open_session

__all__ = ["run_listen", "format_sample"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def _n(value: float | None, digits: int = 0) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _state(p: Any) -> str:
    s: StatePayload = p
    near = [r for r in s.sonar_mm if r is not None]
    return (f"t={s.t:.3f} x={_n(s.x_mm)} y={_n(s.y_mm)} th={math.degrees(s.th_rad):.1f}deg "
            f"v={_n(s.v_mm_s)} w={_n(s.w_deg_s, 1)} batt={s.battery_v:.1f}V "
            f"sonar_min={_n(min(near) if near else None)}"
            f"{' STALL' if s.stall_left or s.stall_right else ''}")


def _fusion(p: Any) -> str:
    f: FusionPayload = p
    r = ",".join(_n(x, 3) for x in f.fuzzy_r)
    return (f"cycle={f.cycle} t={f.t:.3f} d_min={_n(f.d_min_mm)} R=[{r}] "
            f"v={_n(f.fused_v_mm_s)} w={_n(f.fused_w_deg_s, 1)} E={_n(f.total_energy, 3)} "
            f"phase={f.phase} active={','.join(f.active) or '-'}")


def _command(p: Any) -> str:
    c: CommandPayload = p
    return f"cycle={c.cycle} t={c.t:.3f} vel={c.vel_mm_s} rvel={c.rvel_deg_s}"


def _health(p: Any) -> str:
    h: HealthPayload = p
    return (f"link={h.link} sip={_n(h.sip_rate_hz, 1)}Hz p50={_n(h.cycle_p50_us)}us "
            f"p99={_n(h.cycle_p99_us)}us late={h.late_cycles} checksum={h.checksum_errors} "
            f"dropped={h.telemetry_dropped} rejected={h.rejected_inputs}")


def _goal(p: Any) -> str:
    g: GoalInput = p
    return f"x={g.x:.3f}m y={g.y:.3f}m"


def _stop(p: Any) -> str:
    s: StopInput = p
    return f"reason={s.reason!r}"


def _grid(p: Any) -> str:
    g: GridPayload = p
    cells = np.frombuffer(base64.b64decode(g.cells), dtype=np.int8)
    return (f"t={g.t:.3f} frame={g.frame} {g.width}x{g.height} of {g.resolution_mm:g}mm "
            f"origin=({g.origin_x_mm:.0f},{g.origin_y_mm:.0f}) "
            f"occupied={int((cells > 65).sum())} free={int(((cells >= 0) & (cells < 20)).sum())} "
            f"unknown={int((cells < 0).sum())} found={g.found}")


def _fields(p: Any) -> str:
    """Any other payload: its fields but the schema and the robot, as key=value."""
    values = p.model_dump(exclude={"schema_", "robot"}, by_alias=False)
    return " ".join(f"{k}={v}" for k, v in values.items())


_FORMATTERS: dict[str, Callable[[Any], str]] = {
    "state": _state, "fusion": _fusion, "command": _command, "health": _health,
    "goal": _goal, "stop": _stop, "grid": _grid,
}

#: the largest sample ``p2dx listen`` decodes (bytes): a building's grid is some 100 kB
MAX_SAMPLE_BYTES = 1 << 24


def format_sample(key: str, data: bytes, as_json: bool,
                  max_payload_bytes: int = MAX_SAMPLE_BYTES) -> str:
    """One output line for a received sample (text view, JSON line or INVALID line)."""
    suffix = key_suffix(key)
    if suffix not in SCHEMAS:
        text = data[:200].decode("utf-8", "replace")
        if as_json:
            return json.dumps({"key": key, "unknown": text})
        return f"{key} (no schema) {text}"
    try:
        model = validate_payload(suffix, data, max_payload_bytes=max_payload_bytes)
    except PayloadError as exc:
        if as_json:
            return json.dumps({"key": key, "invalid": f"{exc.kind}: {exc.reason}"})
        return f"INVALID {key}: {exc.kind}: {exc.reason}"
    if as_json:
        return json.dumps({"key": key, "payload": json.loads(data)})
    schema = getattr(model, "schema_", "?")
    return f"{key} {schema} {_FORMATTERS.get(suffix, _fields)(model)}"


def run_listen(key: str = "p2dx/**", connect: list[str] | None = None, as_json: bool = False,
               seconds: float | None = None, out: TextIO | None = None) -> int:
    """Print telemetry matching ``key`` until ``seconds`` elapse (None = until Ctrl-C).

    connect: endpoints to connect to (default ["tcp/127.0.0.1:7447"]); peer mode, no listen,
    no multicast scouting. Returns 0 on success or Ctrl-C, 1 if the session cannot be
    opened, 2 for an invalid key expression.
    """
    out = sys.stdout if out is None else out
    endpoints = ["tcp/127.0.0.1:7447"] if connect is None else list(connect)
    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError as exc:
        print(f"p2dx listen: invalid key expression {key!r}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    settings = TelemetrySettings(mode="peer", listen=[], connect=endpoints)
    try:
        session = open_session(settings)
    except TelemetryError as exc:
        print(f"p2dx listen: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    inbox: queue.Queue[str] = queue.Queue()

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put(format_sample(str(sample.key_expr), sample.payload.to_bytes(), as_json))

    def on_alive(sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        name = str(sample.key_expr)
        line = (json.dumps({"key": name, "alive": alive}) if as_json
                else f"{'ALIVE' if alive else 'GONE'} {name}")
        inbox.put(line)

    deadline = None if seconds is None else time.monotonic() + seconds
    try:
        session.declare_subscriber(key, on_sample)
        session.liveliness().declare_subscriber(key, on_alive, history=True)
        while deadline is None or time.monotonic() < deadline:
            timeout = 0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic()))
            try:
                line = inbox.get(timeout=timeout)
            except queue.Empty:
                continue
            print(line, file=out, flush=True)
        while not inbox.empty():
            print(inbox.get_nowait(), file=out, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return EXIT_OK
