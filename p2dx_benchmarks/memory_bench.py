"""Peak resident memory (MB) of `p2dx run` (telemetry on) and of the
emulator `p2dx sim`, as separate processes, during a short real-time mission (/proc VmHWM;
wait4's ru_maxrss would include the forked parent's pages from before exec)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

from p2dx_benchmarks.fleet_bench import free_port

__all__ = ["MemoryBenchOptions", "run_memory_bench"]


@dataclass(frozen=True, slots=True)
class MemoryBenchOptions:
    """Mission length (wall s), world and goal (m)."""

    seconds: float = 8.0
    world: str = "office"
    goal_m: str = "12,5"
    start_timeout_s: float = 30.0


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "fusion_runtime.cli.main", *args]


def _reap(p: subprocess.Popen[bytes], timeout_s: float) -> None:
    """Wait for ``p`` to exit; SIGKILL after ``timeout_s``."""
    try:
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5.0)


def vm_hwm_mb(pid: int) -> float:
    """Peak resident set (VmHWM, MB) of a live process; nan when it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _watch(pids: list[int], seconds: float, period_s: float = 0.1) -> list[float]:
    """Poll VmHWM of ``pids`` for ``seconds``; the last value read for each (MB)."""
    peaks = [float("nan")] * len(pids)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for k, pid in enumerate(pids):
            v = vm_hwm_mb(pid)
            if v == v:
                peaks[k] = v
        time.sleep(period_s)
    return peaks


def _terminate(p: subprocess.Popen[bytes]) -> None:
    """SIGTERM if still running."""
    try:
        os.kill(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass


def _read_pty_path(p: subprocess.Popen[bytes], timeout_s: float) -> str:
    if p.stdout is None:
        raise RuntimeError("p2dx sim: no stdout")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = p.stdout.readline().decode(errors="replace")
        if not line:
            break
        if line.startswith("serial device:"):
            return line.split(":", 1)[1].split()[0]
    raise RuntimeError("p2dx sim did not print its serial device")


def run_memory_bench(opts: MemoryBenchOptions) -> dict[str, Any]:
    """Start `p2dx sim` and `p2dx run`, let the mission run ``seconds``, stop both, report
    each one's peak RSS in MB. Raises RuntimeError if the emulator does not start."""
    sim = subprocess.Popen(_cli("sim", "--world", opts.world), stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL)
    run: subprocess.Popen[bytes] | None = None
    run_mb = sim_mb = float("nan")
    try:
        path = _read_pty_path(sim, opts.start_timeout_s)
        run = subprocess.Popen(
            _cli("run", "--port", path, "--goal", opts.goal_m, "--quiet",
                 "--listen", f"tcp/127.0.0.1:{free_port()}"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        run_mb, sim_mb = _watch([run.pid, sim.pid], opts.seconds)
    finally:
        if run is not None:
            _terminate(run)
            _reap(run, 10.0)
        _terminate(sim)
        _reap(sim, 10.0)
        if sim.stdout is not None:
            sim.stdout.close()
    return {
        "run_peak_mb": run_mb,
        "sim_peak_mb": sim_mb,
        "seconds": opts.seconds,
        "telemetry": True,
        "targets": {"run_peak_mb": 120.0},
    }
