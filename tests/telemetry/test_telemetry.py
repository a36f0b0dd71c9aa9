"""Telemetry over real Zenoh sessions on loopback (free ports), and the fan-out without Zenoh."""

from __future__ import annotations

import functools
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from fusion_runtime.telemetry.publisher import TelemetryFanout, ZenohTelemetry
from fusion_runtime.telemetry.schema import (
    GoalRequest,
    StopRequest,
    TelemetryConfigError,
    command_payload,
    fusion_payload,
    health_payload,
    state_payload,
    validate_payload,
)
from fusion_runtime.telemetry.session import TelemetrySettings, build_zenoh_config, open_session
from tests.support.emulated import free_port, wait_for
from tests.support.samples import make_command, make_cycle, make_health, make_state

REPO = Path(__file__).resolve().parents[2]






@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    assert wait_for(lambda: set(threading.enumerate()) <= before, timeout=3.0), (
        f"leaked threads: {set(threading.enumerate()) - before}")


class ListSink:
    """Sink recording everything, optionally blocking until released."""

    def __init__(self, block: bool = False) -> None:
        self.items: list[tuple[str, bytes, float]] = []
        self.entered = threading.Event()
        self.release = threading.Event()
        if not block:
            self.release.set()
        self.closed = False

    def write(self, key: str, data: bytes, t: float) -> None:
        self.entered.set()
        self.release.wait(10.0)
        self.items.append((key, data, t))

    def close(self) -> None:
        self.closed = True


class Rig:
    """A ZenohTelemetry listening on a free port plus an observer session connected to it."""

    def __init__(self, accept_commands: bool = False, queue_size: int = 256,
                 sinks: tuple[ListSink, ...] = ()) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.settings = TelemetrySettings(robot="r1", listen=[self.endpoint],
                                          accept_commands=accept_commands,
                                          queue_size=queue_size)
        self.config = {"robot": "r1", "cycle_s": 0.1, "r_inf": math.inf}
        self.metrics = {"safety_mm": 480.0, "avg_v_mm_s": 250.0}
        self.metrics_fn: Callable[[], dict[str, Any]] = lambda: self.metrics
        self.telemetry = ZenohTelemetry(self.settings, lambda: self.config,
                                        lambda: self.metrics_fn(), list(sinks))
        self.observer = open_session(TelemetrySettings(listen=[], connect=[self.endpoint]))
        if not wait_for(lambda: bool(self.observer.info.peers_zid())):
            self.close()
            pytest.fail("observer never connected")

    def get_json(self, key: str) -> list[Any]:
        return [json.loads(r.ok.payload.to_bytes()) for r in self.observer.get(key, timeout=3.0)
                if r.ok is not None]

    def close(self) -> None:
        self.telemetry.close()
        self.observer.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


@pytest.fixture
def command_rig() -> Iterator[Rig]:
    r = Rig(accept_commands=True)
    yield r
    r.close()


def test_every_key_arrives_and_validates(rig: Rig) -> None:
    got: dict[str, bytes] = {}
    sub = rig.observer.declare_subscriber(
        "p2dx/r1/**", lambda s: got.setdefault(str(s.key_expr), s.payload.to_bytes()))
    # Routes propagate asynchronously: repeat state until the first one lands.
    assert wait_for(lambda: (rig.telemetry.on_state(make_state()), "p2dx/r1/state" in got)[1],
                    step=0.05)
    rig.telemetry.on_cycle(make_cycle(cycle=7))
    rig.telemetry.on_command(make_command(cycle=7))
    rig.telemetry.on_health(make_health())
    keys = {"p2dx/r1/state", "p2dx/r1/fusion", "p2dx/r1/command", "p2dx/r1/health"}
    assert wait_for(lambda: keys <= set(got))
    sub.undeclare()
    assert validate_payload("state", got["p2dx/r1/state"]) == state_payload(
        make_state(), "r1")
    assert validate_payload("fusion", got["p2dx/r1/fusion"]) == fusion_payload(
        make_cycle(cycle=7), "r1")
    assert validate_payload("command", got["p2dx/r1/command"]) == command_payload(
        make_command(cycle=7), "r1")
    assert validate_payload("health", got["p2dx/r1/health"]) == health_payload(
        make_health(), "r1")
    assert rig.telemetry.dropped == 0


def test_liveliness_token_follows_connection(rig: Rig) -> None:
    events: list[str] = []
    sub = rig.observer.liveliness().declare_subscriber(
        "p2dx/r1/alive", lambda s: events.append(f"{s.kind}:{s.key_expr}"))

    def alive_keys() -> list[str]:
        return [str(r.ok.key_expr) for r in rig.observer.liveliness().get("p2dx/r1/alive",
                                                                           timeout=2.0)
                if r.ok is not None]

    assert alive_keys() == []
    rig.telemetry.on_connected()
    assert wait_for(lambda: events == ["SampleKind.PUT:p2dx/r1/alive"])
    assert alive_keys() == ["p2dx/r1/alive"]
    rig.telemetry.on_disconnected()
    assert wait_for(lambda: events[-1:] == ["SampleKind.DELETE:p2dx/r1/alive"])
    assert alive_keys() == []
    sub.undeclare()


def test_queryables_answer_config_and_metrics(rig: Rig) -> None:
    assert rig.get_json("p2dx/r1/config") == [{"robot": "r1", "cycle_s": 0.1, "r_inf": None}]
    rig.metrics = {"safety_mm": 300.0, "avg_v_mm_s": 210.5}
    assert rig.get_json("p2dx/r1/metrics") == [{"safety_mm": 300.0, "avg_v_mm_s": 210.5}]


def test_failing_provider_replies_error(rig: Rig) -> None:
    def broken() -> dict[str, Any]:
        raise RuntimeError("metrics not ready")

    rig.metrics_fn = broken
    replies = list(rig.observer.get("p2dx/r1/metrics", timeout=2.0))
    assert len(replies) == 1 and replies[0].err is not None
    assert replies[0].err.payload.to_string() == "RuntimeError: metrics not ready"
    assert rig.get_json("p2dx/r1/config")  # the queryables keep serving


def _handshake_inputs(r: Rig) -> None:
    """Put valid stops until one reaches the loop inbox, then drain it."""
    assert wait_for(lambda: (r.observer.put("p2dx/r1/stop", b"{}"),
                             bool(r.telemetry.poll_inputs()))[1], step=0.05)
    time.sleep(0.1)
    r.telemetry.poll_inputs()


def test_commands_validated_rejected_and_counted(command_rig: Rig) -> None:
    r = command_rig
    _handshake_inputs(r)
    bad = [b'{"x": 1, "y"', b'{"x": NaN, "y": 1}', b'{"x": "1", "y": 2}',
           b'{"x": 2000, "y": 0}', b'{"x": 1, "y": 1, "pad": "' + b"a" * 5000 + b'"}']
    for data in bad:
        r.observer.put("p2dx/r1/goal", data)
    r.observer.put("p2dx/r1/goal", b'{"x": 12, "y": 5}')
    r.observer.put("p2dx/r1/stop", b'{"reason": "operator"}')
    inputs: list[GoalRequest | StopRequest] = []
    assert wait_for(lambda: (inputs.extend(r.telemetry.poll_inputs()), len(inputs) >= 2)[1])
    # Goal and stop are separate subscriptions: no order is promised between them.
    assert sorted(inputs, key=lambda i: type(i).__name__) == [GoalRequest(12000.0, 5000.0),
                                                             StopRequest("operator")]
    assert r.telemetry.rejected == {"json": 1, "schema": 3, "oversized": 1}
    assert r.telemetry.rejected_total == 5


def test_commands_ignored_when_not_accepted(rig: Rig) -> None:
    rig.observer.put("p2dx/r1/goal", b'{"x": 1, "y": 1}')
    rig.observer.put("p2dx/r1/stop", b"{}")
    assert rig.get_json("p2dx/r1/config")  # a full round trip after the puts
    time.sleep(0.2)
    assert rig.telemetry.poll_inputs() == []
    assert rig.telemetry.rejected == {}


def test_slow_consumers_never_slow_the_loop() -> None:
    blocked = ListSink(block=True)
    r = Rig(queue_size=16, sinks=(blocked,))
    try:
        sub = r.observer.declare_subscriber("p2dx/r1/**", lambda s: time.sleep(0.02))
        r.telemetry.on_cycle(make_cycle(cycle=0))
        assert blocked.entered.wait(3.0)  # the worker now holds record 0, stuck in the sink
        start = time.perf_counter()
        for i in range(1, 1000):
            r.telemetry.on_cycle(make_cycle(cycle=i))
        elapsed = time.perf_counter() - start
        assert elapsed < 0.5
        assert r.telemetry.dropped == 999 - 16
        blocked.release.set()
        sub.undeclare()
    finally:
        blocked.release.set()
        r.close()
    cycles = [json.loads(d)["cycle"] for _, d, _ in blocked.items]
    assert cycles == list(range(17))  # the first 17 were kept, in order
    assert blocked.closed


def test_listen_port_in_use_is_named() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        settings = TelemetrySettings(listen=[endpoint])
        with pytest.raises(TelemetryConfigError, match=f"{endpoint} is already in use"):
            open_session(settings)
        sink = ListSink()
        with pytest.raises(TelemetryConfigError, match="already in use"):
            ZenohTelemetry(settings, dict, dict, [sink])
        assert sink.closed  # a recorder handed over is finished, not left half-written


def test_default_config_is_loopback_peer_without_multicast() -> None:
    config = build_zenoh_config(TelemetrySettings())
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("connect/endpoints")) == []
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


def test_config_file_first_then_overrides(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] },'
                    ' scouting: { multicast: { enabled: true } } }')
    config = build_zenoh_config(TelemetrySettings(zenoh_config=str(path)))
    assert json.loads(config.get_json("mode")) == "client"
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/10.0.0.1:7447"]
    # the file says multicast on, in so many words: the file decides (this test opens nothing)
    assert json.loads(config.get_json("scouting/multicast/enabled")) is True
    config = build_zenoh_config(TelemetrySettings(zenoh_config=str(path),
                                                  connect=["tcp/10.0.0.2:7447"]))
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/10.0.0.2:7447"]


def test_a_file_without_multicast_gets_it_off(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "peer" }')
    config = build_zenoh_config(TelemetrySettings(zenoh_config=str(path)))
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


def test_listen_in_client_mode_is_an_error_not_dropped() -> None:
    with pytest.raises(TelemetryConfigError, match="client does not listen"):
        build_zenoh_config(TelemetrySettings(mode="client", listen=["tcp/127.0.0.1:7999"],
                                             connect=["tcp/127.0.0.1:7447"]))
    # the default listen endpoint is not something the user asked for: a client just skips it
    config = build_zenoh_config(TelemetrySettings(mode="client", connect=["tcp/127.0.0.1:7447"]))
    assert json.loads(config.get_json("mode")) == "client"


def test_missing_config_file_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nope.json5"
    with pytest.raises(TelemetryConfigError, match="nope.json5"):
        build_zenoh_config(TelemetrySettings(zenoh_config=str(missing)))


def test_example_config_file_loads() -> None:
    example = REPO / "config" / "zenoh-example.json5"
    config = build_zenoh_config(TelemetrySettings(zenoh_config=str(example)))
    assert json.loads(config.get_json("mode")) == "client"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


def test_bad_settings_rejected() -> None:
    with pytest.raises(TelemetryConfigError, match="robot name 'a/b'"):
        TelemetrySettings(robot="a/b")
    with pytest.raises(TelemetryConfigError, match="telemetry.mode 'broker'"):
        TelemetrySettings(mode="broker")
    with pytest.raises(TelemetryConfigError, match="telemetry.queue_size"):
        TelemetrySettings(queue_size=0)


def test_fanout_without_zenoh_publishes_same_bytes_in_order() -> None:
    a, b = ListSink(), ListSink()
    fan = TelemetryFanout("r2", [a], health_period_s=1.0)
    fan.add_sink(b)
    fan.on_state(make_state(t=0.1))
    fan.on_cycle(make_cycle(cycle=1, t=0.1))
    fan.on_command(make_command(cycle=1, t=0.1))
    for t in (0.0, 0.5, 1.0, 1.2, 2.1):
        fan.on_health(make_health(t=t))
    fan.close()
    assert a.items == b.items and a.closed and b.closed
    assert [k for k, _, _ in a.items] == ["p2dx/r2/state", "p2dx/r2/fusion", "p2dx/r2/command",
                                          "p2dx/r2/health", "p2dx/r2/health", "p2dx/r2/health"]
    assert [t for k, _, t in a.items if k.endswith("health")] == [0.0, 1.0, 2.1]
    assert json.loads(a.items[1][1])["robot"] == "r2"
    assert fan.published == 6 and fan.dropped == 0
    fan.on_state(make_state())  # after close: ignored, not an error
    assert fan.published == 6


def test_fanout_survives_a_failing_sink() -> None:
    class Broken(ListSink):
        def write(self, key: str, data: bytes, t: float) -> None:
            raise OSError("disk full")

    good = ListSink()
    fan = TelemetryFanout("p2dx", [Broken(), good])
    fan.on_command(make_command())
    fan.on_command(make_command(cycle=8))
    fan.close()
    assert [json.loads(d)["cycle"] for _, d, _ in good.items] == [7, 8]


def _port_is_free(port: int) -> bool:
    """True when a plain TCP socket can listen on 127.0.0.1:port (no listener holds it)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is not a holder
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


def _has_peers(session: zenoh.Session) -> bool:
    return bool(session.info.peers_zid())


def test_zenoh_session_closed_and_reusable_port() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    settings = TelemetrySettings(listen=[endpoint])
    for i in range(2):  # the port is released by close(): a second open works
        tel = ZenohTelemetry(settings, functools.partial(dict, open=i), dict)
        session: zenoh.Session = tel._session
        assert not session.is_closed() and not _port_is_free(port)
        # it listens on that very port: a peer connecting there gets the config it serves
        peer = open_session(TelemetrySettings(listen=[], connect=[endpoint]))
        try:
            assert wait_for(functools.partial(_has_peers, peer))
            got = [json.loads(r.ok.payload.to_bytes())
                   for r in peer.get("p2dx/p2dx/config", timeout=3.0) if r.ok is not None]
            assert got == [{"open": i}]
        finally:
            peer.close()
        tel.close()
        assert session.is_closed()
        tel.close()  # idempotent: no error, still closed
        assert session.is_closed()
        assert wait_for(lambda: _port_is_free(port), timeout=2.0)
    plain = open_session(settings)
    assert not plain.is_closed() and not _port_is_free(port)
    plain.close()
    assert plain.is_closed() and wait_for(lambda: _port_is_free(port), timeout=2.0)


def test_a_lossless_fanout_waits_for_a_slow_sink_and_keeps_every_record() -> None:
    """A lockstep run's telemetry: the loop waits for room rather than drop, so a sink that
    takes its time still gets every record, in order (the same load drops most of them
    without ``lossless``, see above)."""
    class SlowSink(ListSink):
        def write(self, key: str, data: bytes, t: float) -> None:
            time.sleep(0.002)
            super().write(key, data, t)

    slow = SlowSink()
    fan = TelemetryFanout("r3", [slow], queue_size=4, lossless=True)
    for i in range(60):
        fan.on_cycle(make_cycle(cycle=i))
    fan.close()
    assert fan.dropped == 0 and fan.published == 60
    assert [json.loads(d)["cycle"] for _, d, _ in slow.items] == list(range(60))
