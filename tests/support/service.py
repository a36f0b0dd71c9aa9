"""A served robot for the service tests: ``p2dx sim`` on a real pty with a truth file, ``p2dx
serve`` on it with its own Zenoh port, and a Zenoh client session that queries, subscribes
and puts, as a user's program would. Everything is a real process on loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from tests.support.emulated import free_port, wait_for

__all__ = ["ServedRobot", "served_robot", "start_sim", "start_serve", "client_session",
           "QueryError", "truth_rows", "stop_process"]

P2DX = str(Path(sys.executable).with_name("p2dx"))


class QueryError(Exception):
    """An error reply; ``body`` is its JSON (ErrorReply)."""

    def __init__(self, body: dict[str, Any]) -> None:
        super().__init__(f"{body.get('kind')}: {body.get('reason')}")
        self.body = body


def client_session(port: int, timeout_s: float = 30.0) -> zenoh.Session:
    """A Zenoh client session to the service listening on 127.0.0.1:``port``, no scouting;
    tried again until the service listens (``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        try:
            return zenoh.open(cfg)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def start_sim(tmp: Path, world: str, args: Sequence[str] = (), name: str = "sim"
              ) -> tuple[subprocess.Popen[str], Path, Path]:
    """``p2dx sim`` on a pty linked at tmp/<name>.link with truth at tmp/<name>-truth.jsonl;
    returns (process, link, truth) once the link exists."""
    link = tmp / f"{name}.link"
    truth = tmp / f"{name}-truth.jsonl"
    proc = subprocess.Popen([P2DX, "sim", "--world", world, "--link", str(link), "--truth",
                             str(truth), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    if not wait_for(link.exists, timeout=20.0):
        _, out, _ = stop_process(proc)
        raise RuntimeError(f"p2dx sim made no link in 20 s: {out}")
    return proc, link, truth


def start_serve(port_path: Path | str, zenoh_port: int, runs: Path, robot: str = "p2dx",
                args: Sequence[str] = ()) -> subprocess.Popen[str]:
    """``p2dx serve`` on ``port_path`` listening for Zenoh on 127.0.0.1:``zenoh_port``."""
    return subprocess.Popen([P2DX, "serve", "--port", str(port_path), "--robot", robot,
                             "--listen", f"tcp/127.0.0.1:{zenoh_port}", "--runs", str(runs),
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop_process(proc: subprocess.Popen[str], sig: int = signal.SIGTERM,
                 timeout_s: float = 15.0) -> tuple[int, str, str]:
    """Signal ``proc`` and wait (killing it past ``timeout_s``); (exit code, stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out or "", err or ""


def truth_rows(path: Path) -> list[dict[str, Any]]:
    """The emulator's truth rows so far (a row being written is skipped)."""
    rows: list[dict[str, Any]] = []
    if not path.exists():
        return rows
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


@dataclass
class ServedRobot:
    """One emulator, one service and a client session on it."""

    robot: str
    sim: subprocess.Popen[str]
    serve: subprocess.Popen[str]
    link: Path
    truth: Path
    runs: Path
    zenoh_port: int
    session: zenoh.Session
    received: dict[str, deque[dict[str, Any]]] = field(default_factory=dict)
    _subs: list[Any] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def key(self, suffix: str) -> str:
        return f"p2dx/{self.robot}/{suffix}"

    def subscribe(self, suffix: str, keep: int = 10000) -> deque[dict[str, Any]]:
        """Collect every payload published on ``suffix`` (JSON dicts, oldest first)."""
        box: deque[dict[str, Any]] = deque(maxlen=keep)
        self.received[suffix] = box

        def take(sample: zenoh.Sample) -> None:
            with self._lock:
                box.append(json.loads(sample.payload.to_bytes()))

        self._subs.append(self.session.declare_subscriber(self.key(suffix), take))
        return box

    def query(self, suffix: str, body: dict[str, Any] | bytes, timeout_s: float = 15.0
              ) -> dict[str, Any]:
        """One query; the ok reply's JSON, or QueryError for an error reply, TimeoutError for
        none."""
        payload = body if isinstance(body, bytes) else json.dumps(body).encode()
        for reply in self.session.get(self.key(suffix), payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                return dict(json.loads(reply.ok.payload.to_bytes()))
            err = reply.err
            raise QueryError(json.loads(err.payload.to_bytes()) if err is not None else {})
        raise TimeoutError(f"no reply on {self.key(suffix)} within {timeout_s} s")

    def put(self, suffix: str, body: dict[str, Any] | bytes) -> None:
        payload = body if isinstance(body, bytes) else json.dumps(body).encode()
        self.session.put(self.key(suffix), payload)

    def wait_status(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float = 30.0
                    ) -> dict[str, Any]:
        """Poll the status query until ``pred`` holds; the last status."""
        deadline = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < deadline:
            try:
                last = self.query("status", {}, timeout_s=2.0)
            except (TimeoutError, QueryError):
                time.sleep(0.1)
                continue
            if pred(last):
                return last
            time.sleep(0.1)
        raise AssertionError(f"status never matched within {timeout_s} s; last {last}")

    def wait_result(self, goal_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
        """The goal's result from the nav/result publications (subscribe first)."""
        box = self.received["nav/result"]
        found: list[dict[str, Any]] = []

        def seen() -> bool:
            with self._lock:
                found[:] = [r for r in box if r["goal_id"] == goal_id]
            return bool(found)

        if not wait_for(seen, timeout=timeout_s, step=0.05):
            raise AssertionError(f"no result for {goal_id} within {timeout_s} s")
        return found[0]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        if not self.session.is_closed():
            self.session.close()


@contextmanager
def served_robot(tmp: Path, world: str = "open_room", sim_args: Sequence[str] = (),
                 serve_args: Sequence[str] = (), robot: str = "p2dx",
                 subscribe: Sequence[str] = ("nav/result",)) -> Iterator[ServedRobot]:
    """An emulator, a service connected to it (status says connected) and a client session;
    everything is stopped (SIGTERM, then kill) at the end."""
    sim, link, truth = start_sim(tmp, world, sim_args, name=f"sim-{robot}")
    zport = free_port()
    runs = tmp / f"runs-{robot}"
    serve = start_serve(link, zport, runs, robot, serve_args)
    session = client_session(zport)
    served = ServedRobot(robot, sim, serve, link, truth, runs, zport, session)
    try:
        for suffix in subscribe:
            served.subscribe(suffix)
        served.wait_status(lambda s: s["link"] == "connected", timeout_s=30.0)
        yield served
    finally:
        served.close()
        stop_process(serve)
        stop_process(sim)
