"""The largest fleet this machine runs in real time (10 Hz) with under 0.5 %
of commands late. Each robot = its own emulator process (a ``TimedServer`` on its own pty) and
its own ``p2dx run`` process with telemetry on (own Zenoh session, own free loopback port)."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from p2dx_benchmarks.latency_bench import LatencyLog, TimedServer, latency_summary
from sim_device.emulator import Emulator, EmulatorSettings
from sim_device.serve import ServeOptions

__all__ = ["FleetBenchOptions", "free_port", "run_stage", "run_fleet_bench"]


@dataclass(frozen=True, slots=True)
class FleetBenchOptions:
    """Ramp of fleet sizes, measured seconds per stage, late threshold (ms), pass fraction."""

    sizes: tuple[int, ...] = (5, 10, 20, 35, 50, 60)
    fleet_max: int = 60
    seconds: float = 10.0
    late_ms: float = 100.0
    max_late_fraction: float = 0.005
    world: str = "office"
    goal_m: str = "12,5"
    connect_timeout_s: float = 60.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _emulator_worker(conn: Connection, world: str, seed: int) -> None:
    """One robot's emulator: report the pty, 'ready' at the first command, measure on 'go'."""
    server = TimedServer(Emulator(EmulatorSettings(world=world, seed=seed)), ServeOptions())
    th = threading.Thread(target=server.run, name="emulator", daemon=True)
    th.start()
    try:
        conn.send(("path", server.pty_path))
        ready_sent = False
        while True:
            if not ready_sent and server.snapshot().first_command_ns:
                conn.send(("ready", None))
                ready_sent = True
            if conn.poll(0.05):
                msg, arg = conn.recv()
                if msg == "go":
                    with server._lock:
                        first = server.log.first_command_ns or 1
                        server.log = LatencyLog(first_command_ns=first)
                        server._sip_ns = 0
                    time.sleep(float(arg))
                    conn.send(("result", server.snapshot()))
                elif msg == "stop":
                    break
    finally:
        server.stop()
        th.join(5)
        server.close()


def _runtime_cmd(port: str, goal: str, zenoh_port: int) -> list[str]:
    return [sys.executable, "-m", "fusion_runtime.cli.main", "run", "--port", port, "--goal", goal,
            "--quiet", "--listen", f"tcp/127.0.0.1:{zenoh_port}"]


def _stop_process(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def run_stage(n: int, opts: FleetBenchOptions) -> dict[str, Any]:
    """Run ``n`` robots for ``opts.seconds`` measured seconds; late fraction and latencies."""
    ctx = mp.get_context("fork")
    workers: list[tuple[Any, Connection]] = []
    runtimes: list[subprocess.Popen[bytes]] = []
    env = dict(os.environ)
    error = ""
    logs: list[LatencyLog] = []
    try:
        for i in range(n):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_emulator_worker, args=(child, opts.world, i), daemon=True)
            proc.start()
            workers.append((proc, parent))
        for _, conn in workers:
            if not conn.poll(opts.connect_timeout_s):
                raise RuntimeError("an emulator did not report its pty")
            _, path = conn.recv()
            runtimes.append(subprocess.Popen(
                _runtime_cmd(path, opts.goal_m, free_port()), env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))
        deadline = time.monotonic() + opts.connect_timeout_s
        for k, (_, conn) in enumerate(workers):
            if not conn.poll(max(0.0, deadline - time.monotonic())):
                code = runtimes[k].poll()
                raise RuntimeError(f"robot {k}: runtime sent no command (exit code {code})")
            conn.recv()
        for _, conn in workers:
            conn.send(("go", opts.seconds))
        for k, (_, conn) in enumerate(workers):
            if not conn.poll(opts.seconds + 30.0):
                raise RuntimeError(f"robot {k}: emulator gave no result")
            logs.append(conn.recv()[1])
    except (RuntimeError, OSError, EOFError) as exc:
        error = str(exc)
    finally:
        for p in runtimes:
            _stop_process(p)
        for proc, conn in workers:
            try:
                conn.send(("stop", None))
            except (OSError, BrokenPipeError):
                pass
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join(5)
            conn.close()
    merged = LatencyLog()
    for log in logs:
        merged.latencies_ns.extend(log.latencies_ns)
        merged.sips += log.sips
        merged.missed += log.missed
    s = latency_summary(merged, opts.late_ms)
    bad = s["late"] + s["missed"]
    frac = bad / s["sips"] if s["sips"] else 1.0
    ok = not error and len(logs) == n and frac < opts.max_late_fraction
    return {"n": n, "passed": ok, "late_fraction": frac, "error": error, **s}


def run_fleet_bench(opts: FleetBenchOptions) -> dict[str, Any]:
    """Ramp the fleet size until a stage fails or ``fleet_max``; the largest passing N."""
    stages: list[dict[str, Any]] = []
    best = 0
    sizes = [n for n in opts.sizes if n <= opts.fleet_max]
    if opts.fleet_max not in sizes and opts.fleet_max > (sizes[-1] if sizes else 0):
        sizes.append(opts.fleet_max)
    for n in sizes:
        stage = run_stage(n, opts)
        stages.append(stage)
        if not stage["passed"]:
            break
        best = n
    return {
        "largest_passing_n": best,
        "stages": stages,
        "seconds_per_stage": opts.seconds,
        "late_rule": f"SIP->command > {opts.late_ms:g} ms or missed cycle; pass < "
                     f"{opts.max_late_fraction * 100:g} %",
    }
