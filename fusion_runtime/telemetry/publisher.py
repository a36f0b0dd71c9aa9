"""Loop listeners that publish: TelemetryFanout (bounded queue -> worker thread -> sinks) and
ZenohTelemetry (the fan-out plus Zenoh publishers, liveliness, queryables and inputs).

Theory of operation: the loop calls ``on_*`` with its frozen records; each call is one
``put_nowait`` of the record onto a bounded queue (full -> drop and count in ``dropped``), so
the loop never waits for Zenoh, the disk or a slow subscriber. One daemon thread turns each
record into its versioned payload (telemetry_schema), serializes it once, and hands exactly the
same ``(key, json bytes, t)`` to every sink: the Zenoh publisher sink, the MCAP recorder, tests.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import zenoh

from fusion_runtime.records import (
    CommandSample,
    CycleRecord,
    GridSample,
    HealthSample,
    NavFeedbackSample,
    NavResultSample,
    StateSample,
)
from fusion_runtime.telemetry.listener import QueuedListener
from fusion_runtime.telemetry.schema import (
    INPUT_SUFFIXES,
    OUTPUT_SUFFIXES,
    GoalInput,
    GoalRequest,
    PayloadError,
    StopInput,
    StopRequest,
    json_safe,
    key_for,
    to_request,
    validate_payload,
    validate_robot_name,
)
from fusion_runtime.telemetry.session import SettingsLike, open_session
from p2dx_records.inbox import Inbox

__all__ = ["Sink", "TelemetryFanout", "ZenohTelemetry", "GoalRequest", "StopRequest"]

_log = logging.getLogger(__name__)

_WAKE = object()  # sentinel that only wakes the worker (liveliness changes)

#: the records the fan-out publishes, each on its key (schema.OUTPUT_SUFFIXES)
Published = (StateSample | CycleRecord | CommandSample | HealthSample | GridSample
             | NavFeedbackSample | NavResultSample)
_RECORDS = (StateSample, CycleRecord, CommandSample, HealthSample, GridSample,
            NavFeedbackSample, NavResultSample)


class Sink(Protocol):
    """Receives every published sample: key expression, JSON bytes, loop time t (s)."""

    def write(self, key: str, data: bytes, t: float) -> None: ...

    def close(self) -> None: ...


class TelemetryFanout(QueuedListener):
    """Loop listener: queue records without blocking, serialize them on one thread, fan out.

    Args:
        robot: robot name used in keys and payloads.
        sinks: receivers of every (key, bytes, t); closed by close().
        queue_size: bound of the loop -> worker queue (samples).
        health_period_s: minimum interval between health samples (s, record clock).
        housekeeping: optional callable run on the worker thread after each item / idle tick.
        idle_s: worker idle tick (s).
        lossless: the loop waits for room in the queue rather than drop (a lockstep run).
    """

    def __init__(
        self,
        robot: str,
        sinks: Sequence[Sink] = (),
        *,
        queue_size: int = 256,
        health_period_s: float = 1.0,
        housekeeping: Callable[[], None] | None = None,
        idle_s: float = 0.05,
        lossless: bool = False,
    ) -> None:
        self.robot = validate_robot_name(robot)
        super().__init__(queue_size, lossless, name=f"telemetry-{robot}")
        self._sinks = list(sinks)
        self._health_period_s = health_period_s
        self._last_health_t = -math.inf
        self._last_health_wall = -math.inf
        self._last_health_link = ""
        self._housekeeping = housekeeping
        self._idle_s = idle_s
        self._published = 0
        self._sink_errors = 0
        self.start_worker()

    @property
    def published(self) -> int:
        """Samples handed to the sinks."""
        return self._published

    def poll_inputs(self) -> list[GoalRequest | StopRequest]:
        """A fan-out without a session takes no inputs (LoopTelemetry)."""
        return []

    @property
    def rejected_total(self) -> int:
        """Nothing is refused where nothing is taken (LoopTelemetry)."""
        return 0

    def add_sink(self, sink: Sink) -> None:
        """Attach one more sink (before samples flow, ideally)."""
        self._sinks.append(sink)

    def on_health(self, sample: HealthSample) -> None:
        """Queue a health sample unless one was queued less than health_period_s ago, on the
        record clock or on the host's (the record clock stands still while no SIP comes); a
        sample whose link state changed always goes."""
        now = time.monotonic()
        if (sample.link == self._last_health_link
                and sample.t - self._last_health_t < self._health_period_s
                and now - self._last_health_wall < self._health_period_s):
            return
        self._last_health_t = sample.t
        self._last_health_wall = now
        self._last_health_link = sample.link
        self._put(sample)

    def wake(self) -> None:
        """Make the worker run housekeeping soon (best effort, never blocks)."""
        self.nudge(_WAKE)  # when full: the worker is busy and runs housekeeping after each item

    def wait_s(self) -> float:
        """The worker's idle tick (s): housekeeping runs at least this often."""
        return self._idle_s

    def take(self, item: object) -> None:
        """Publish a record on the worker thread, then run the housekeeping."""
        if isinstance(item, _RECORDS):
            try:
                self._emit(item)
            except Exception:  # noqa: BLE001 - a bad record must not stop the housekeeping
                _log.exception("telemetry could not publish %r", type(item).__name__)
        if self._housekeeping is not None:
            self._housekeeping()

    def _emit(self, record: Published) -> None:
        suffix, build = OUTPUT_SUFFIXES[type(record)]
        payload = build(record, self.robot)
        data = payload.model_dump_json().encode()
        key = key_for(self.robot, suffix)
        t = float(record.t)
        for sink in self._sinks:
            try:
                sink.write(key, data, t)
            except Exception:  # noqa: BLE001 - one bad sink must not stop the others
                self._sink_errors += 1
                if self._sink_errors == 1:
                    _log.exception("telemetry sink %r failed (logged once)", sink)
        self._published += 1

    def close(self, timeout_s: float = 2.0) -> None:
        """Publish what is queued, stop the worker, close the sinks. Idempotent."""
        if not self.stop_worker(timeout_s):
            return
        _close_all(self._sinks)


class _ZenohSink:
    """Publishers declared once per key, congestion control DROP, JSON encoding."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self._publishers = {
            key_for(robot, suffix): session.declare_publisher(
                key_for(robot, suffix),
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            for suffix, _ in OUTPUT_SUFFIXES.values()
        }

    def write(self, key: str, data: bytes, t: float) -> None:
        self._publishers[key].put(data)

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()


def _close_all(sinks: Sequence[Sink]) -> None:
    for sink in sinks:
        try:
            sink.close()
        except Exception:  # noqa: BLE001
            _log.exception("closing telemetry sink %r failed", sink)


class ZenohTelemetry:
    """Loop listener publishing over Zenoh; also serves config/metrics and, if enabled, inputs.

    Args:
        settings: TelemetrySettings or any object with the same attributes.
        config_provider: returns the active configuration as a JSON-able dict (called from a
            Zenoh thread on each query of p2dx/<robot>/config).
        metrics_provider: returns the Table 3 indexes so far (p2dx/<robot>/metrics).
        sinks: extra sinks receiving exactly what is published (e.g. McapRecorder).
        session: an already open session to use (not closed by close()); default: open one.
        goal_bound_m: bound on |x|, |y| of goal inputs (m).
        lossless: samples wait for room in the publish queue rather than drop (for a loop in
            lockstep with an emulator, which keeps no wall-clock pace).

    Raises TelemetryConfigError if the session cannot be opened (e.g. listen port in use).
    """

    def __init__(
        self,
        settings: SettingsLike,
        config_provider: Callable[[], dict[str, Any]],
        metrics_provider: Callable[[], dict[str, Any]],
        sinks: Sequence[Sink] = (),
        *,
        session: zenoh.Session | None = None,
        goal_bound_m: float = 1000.0,
        lossless: bool = False,
    ) -> None:
        self.robot = validate_robot_name(settings.robot)
        self._max_payload_bytes = settings.max_payload_bytes
        self._goal_bound_m = goal_bound_m
        self._config_provider = config_provider
        self._metrics_provider = metrics_provider
        self._owns_session = session is None
        try:
            self._session = open_session(settings) if session is None else session
        except Exception:
            _close_all(sinks)  # they were handed to us: do not leave a half-written recording
            raise
        self._inbox: Inbox[GoalRequest | StopRequest] = Inbox(settings.queue_size)
        self._want_alive = False
        self._token: zenoh.LivelinessToken | None = None
        self._alive_key = key_for(self.robot, "alive")
        self._declared: list[Any] = []
        try:
            self._zenoh_sink = _ZenohSink(self._session, self.robot)
            self._declared.append(self._session.declare_queryable(
                key_for(self.robot, "config"), self._answer(config_provider)))
            self._declared.append(self._session.declare_queryable(
                key_for(self.robot, "metrics"), self._answer(metrics_provider)))
            if settings.accept_commands:
                for suffix in INPUT_SUFFIXES:
                    self._declared.append(self._session.declare_subscriber(
                        key_for(self.robot, suffix), self._input_handler(suffix)))
        except Exception:
            self._close_session()
            _close_all(sinks)
            raise
        self._fanout = TelemetryFanout(
            self.robot, [self._zenoh_sink, *sinks], queue_size=settings.queue_size,
            health_period_s=settings.health_period_s, housekeeping=self._sync_liveliness,
            lossless=lossless,
        )

    # --- loop side -------------------------------------------------------------------------
    @property
    def dropped(self) -> int:
        """Samples dropped because the publish queue was full."""
        return self._fanout.dropped

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected inputs per reason kind (oversized, json, schema, inbox_full)."""
        return self._inbox.rejected

    @property
    def rejected_total(self) -> int:
        """All rejected inputs (HealthSample.rejected_inputs)."""
        return self._inbox.rejected_total

    def on_state(self, sample: StateSample) -> None:
        """Publish on p2dx/<robot>/state (queued, never blocks)."""
        self._fanout.on_state(sample)

    def on_cycle(self, record: CycleRecord) -> None:
        """Publish on p2dx/<robot>/fusion (queued, never blocks)."""
        self._fanout.on_cycle(record)

    def on_command(self, sample: CommandSample) -> None:
        """Publish on p2dx/<robot>/command (queued, never blocks)."""
        self._fanout.on_command(sample)

    def on_health(self, sample: HealthSample) -> None:
        """Publish on p2dx/<robot>/health at most every health_period_s."""
        self._fanout.on_health(sample)

    def on_grid(self, sample: GridSample) -> None:
        """Publish on p2dx/<robot>/grid (queued, never blocks)."""
        self._fanout.on_grid(sample)

    def on_nav_feedback(self, sample: NavFeedbackSample) -> None:
        """Publish on p2dx/<robot>/nav/feedback (queued, never blocks)."""
        self._fanout.on_nav_feedback(sample)

    def on_nav_result(self, sample: NavResultSample) -> None:
        """Publish on p2dx/<robot>/nav/result (queued; waits for room rather than drop it:
        every accepted goal has exactly one result)."""
        self._fanout.on_nav_result(sample)

    def on_connected(self) -> None:
        """Robot link up: the worker declares the liveliness token p2dx/<robot>/alive."""
        self._want_alive = True
        self._fanout.wake()

    def on_disconnected(self) -> None:
        """Robot link down: the worker undeclares the liveliness token."""
        self._want_alive = False
        self._fanout.wake()

    def poll_inputs(self) -> list[GoalRequest | StopRequest]:
        """Drain the validated inputs received since the last call (oldest first)."""
        return self._inbox.drain()

    # --- Zenoh side --------------------------------------------------------------------------
    def _sync_liveliness(self) -> None:
        want = self._want_alive
        if want and self._token is None:
            self._token = self._session.liveliness().declare_token(self._alive_key)
        elif not want and self._token is not None:
            self._token.undeclare()
            self._token = None

    def _answer(self, provider: Callable[[], dict[str, Any]]) -> Callable[[zenoh.Query], None]:
        def reply(query: zenoh.Query) -> None:
            try:
                body = json.dumps(json_safe(provider()), default=str)
            except Exception as exc:  # noqa: BLE001 - report to the querier, keep serving
                query.reply_err(f"{type(exc).__name__}: {exc}")
                return
            query.reply(query.key_expr, body, encoding=zenoh.Encoding.APPLICATION_JSON)

        return reply

    def _input_handler(self, suffix: str) -> Callable[[zenoh.Sample], None]:
        def handle(sample: zenoh.Sample) -> None:
            data = sample.payload.to_bytes()
            try:
                model = validate_payload(
                    suffix, data, max_payload_bytes=self._max_payload_bytes,
                    goal_bound_m=self._goal_bound_m,
                )
            except PayloadError as exc:
                self._reject(exc.kind, f"{sample.key_expr}: {exc.reason}")
                return
            if not isinstance(model, (GoalInput, StopInput)):
                return  # unreachable with INPUT_SUFFIXES; keeps the types honest
            if not self._inbox.push(to_request(model)):
                self._reject("inbox_full", f"{sample.key_expr}: loop is not polling inputs")

        return handle

    def _reject(self, kind: str, message: str) -> None:
        if self._inbox.refuse(kind) == 1:
            _log.warning("rejected telemetry input (%s, logged once per kind): %s", kind, message)

    def close(self) -> None:
        """Flush queued samples, undeclare everything, close the session if we opened it."""
        self._want_alive = False
        self._fanout.close()  # closes the publishers and the extra sinks
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        self._close_session()

    def _close_session(self) -> None:
        for entity in self._declared:
            entity.undeclare()
        self._declared.clear()
        if self._owns_session and not self._session.is_closed():
            self._session.close()
