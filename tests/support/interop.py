"""Helpers for the opt-in interop suite: where the ARIA / AMRISim builds are (environment
variables printed by ../shared/interop/build.sh), running AMRISim headless, a minimal ARCOS
client over TCP for AMRISim (SIM_SET_POSE 224, SIM_STAT 237 -> SIMSTAT 0x62), and our emulator
in a background thread. Lengths in mm, angles in degrees, times in s."""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.support.emulated import free_port

HOW = ("build them with ../shared/interop/build.sh ARIACODA_GIT AMRISIM_GIT OUT and export the "
       "lines it prints (ARIA, AMRISIM, LD_LIBRARY_PATH)")


def aria_dir() -> Path:
    """$ARIA (the AriaCoda build with examples/); skips the test when absent."""
    value = os.environ.get("ARIA")
    if not value:
        pytest.skip(f"ARIA is not set: {HOW}")
    path = Path(value)
    if not (path / "examples" / "simpleConnect").is_file():
        pytest.skip(f"ARIA={value} has no built examples/simpleConnect: {HOW}")
    return path


def tool(name: str) -> Path:
    """sipDump or mapcheck: in $P2DX_INTEROP_TOOLS, else next to $ARIA (build.sh's OUT)."""
    base = os.environ.get("P2DX_INTEROP_TOOLS")
    folder = Path(base) if base else aria_dir().parent
    exe = folder / name
    if not exe.is_file():
        pytest.skip(f"{exe} not found: {HOW} (or set P2DX_INTEROP_TOOLS)")
    return exe


def amrisim_dir() -> Path:
    """$AMRISIM (the AMRISim build); skips when absent or when Xvfb is missing."""
    value = os.environ.get("AMRISIM")
    if not value:
        pytest.skip(f"AMRISIM is not set: {HOW}")
    path = Path(value)
    if not (path / "AMRISim").is_file():
        pytest.skip(f"AMRISIM={value} has no AMRISim binary: {HOW}")
    if shutil.which("Xvfb") is None and not os.environ.get("DISPLAY"):
        pytest.skip("AMRISim needs an X display: install Xvfb (build.sh does) or set DISPLAY")
    return path


def wait_port(port: int, timeout_s: float) -> bool:
    """True once 127.0.0.1:port accepts a connection (the probe is closed at once)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
            return True
        time.sleep(0.2)
    return False


def aria_env() -> dict[str, str]:
    """The environment for ARIA programs: LD_LIBRARY_PATH includes $ARIA/lib."""
    env = dict(os.environ)
    lib = str(aria_dir() / "lib")
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH")
                                    else "")
    return env


def stop(proc: subprocess.Popen[bytes] | subprocess.Popen[str]) -> None:
    """End a process we started: SIGTERM by its pid, then SIGKILL after 5 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


_XVFB: subprocess.Popen[bytes] | None = None


def display() -> str:
    """An X display for AMRISim: $DISPLAY, else Xvfb :99 (started once for the session, or
    one already running there is used as it is)."""
    global _XVFB
    if os.environ.get("DISPLAY"):
        return os.environ["DISPLAY"]
    if _XVFB is not None and _XVFB.poll() is None:
        return ":99"
    if not Path("/tmp/.X99-lock").exists():
        _XVFB = subprocess.Popen(["Xvfb", ":99", "-nolisten", "tcp"], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        time.sleep(1.0)
        if _XVFB.poll() is not None:  # lost a race for :99: use whoever holds it
            _XVFB = None
    return ":99"


def stop_display() -> None:
    """End the Xvfb this module started, if any."""
    global _XVFB
    if _XVFB is not None:
        stop(_XVFB)
        _XVFB = None


@contextlib.contextmanager
def amrisim(map_path: Path, model: str = "p3dx-nolaser",
            log: Path | None = None) -> Iterator[int]:
    """Run AMRISim headless on a free loopback port with ``map_path``; yields the port."""
    root = amrisim_dir()
    port = free_port()
    env = aria_env()
    env.update({"AMRISIM": str(root), "DISPLAY": display()})
    out = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115
    proc = subprocess.Popen(
        [str(root / "AMRISim"), "--no-gui", "--no-network-discovery", "--no-crash-debug",
         "--no-crash-restart", "--bind-to-address", "127.0.0.1", "-p", str(port),
         "-m", str(map_path), "-r", f"{model}:robot1"],
        env=env, stdout=out, stderr=subprocess.STDOUT, cwd=str(root))
    try:
        if not wait_port(port, 60.0):
            raise AssertionError(f"AMRISim did not listen on {port} (log: {log})")
        time.sleep(0.5)
        yield port
    finally:
        stop(proc)
        if log is not None:
            out.close()  # type: ignore[union-attr]


# ------------------------------------------------------------ a minimal ARCOS TCP client
def _checksum(body: bytes) -> int:
    """ARCOS.md 1.2: big-endian 16-bit words summed mod 65536; an odd last byte XORed in."""
    total = 0
    for i in range(0, len(body) - 1, 2):
        total = (total + (body[i] << 8 | body[i + 1])) & 0xFFFF
    if len(body) & 1:
        total ^= body[-1]
    return total


def packet(body: bytes) -> bytes:
    """FA FB, count, body (id + payload), checksum high byte first (ARCOS.md 1.1)."""
    c = _checksum(body)
    return b"\xfa\xfb" + bytes([len(body) + 2]) + body + bytes([c >> 8, c & 0xFF])


def int_command(cmd: int, value: int) -> bytes:
    """A command with an integer argument: 0x3B (>= 0) or 0x1B (< 0), then |value| LE."""
    return packet(bytes([cmd, 0x3B if value >= 0 else 0x1B]) + struct.pack("<H", abs(value)))


SYNC = [bytes.fromhex("FA FB 03 00 00 00"), bytes.fromhex("FA FB 03 01 00 01"),
        bytes.fromhex("FA FB 03 02 00 02")]
OPEN = bytes.fromhex("FA FB 03 01 00 01")
PULSE = SYNC[0]
CLOSE = bytes.fromhex("FA FB 03 02 00 02")


@dataclass
class SimStat:
    """True pose from AMRISim's SIMSTAT packet (0x62): mm, mm, deg; and the odometry error
    its robot model applies now (EmulatePioneer::sendSIMSTAT: flag bit 2 when it has one, then
    Stage's integration error: x, y in mm per m and th in deg per rad, each sent times 10e6),
    all 0 without one. In random_each_update mode it is the latest draw."""

    x_mm: float
    y_mm: float
    th_deg: float
    odometry_error: bool = False
    odometry_error_xyth: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ArcosTcp:
    """Talk ARCOS to a TCP robot server (AMRISim or our emulator) with literal packets."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def packets(self, seconds: float) -> list[bytes]:
        """Every packet body (id + payload, checksum checked) arriving within seconds."""
        out: list[bytes] = []
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            r, _, _ = select.select([self.sock], [], [], left)
            if r:
                data = self.sock.recv(65536)
                if not data:
                    break
                self.buf += data
            while True:
                i = self.buf.find(b"\xfa\xfb")
                if i < 0 or len(self.buf) < i + 3:
                    break
                end = i + 3 + self.buf[i + 2]
                if len(self.buf) < end:
                    break
                body, cs = self.buf[i + 3:end - 2], self.buf[end - 2:end]
                self.buf = self.buf[end:]
                if _checksum(body) == (cs[0] << 8 | cs[1]):
                    out.append(body)
        return out

    def connect(self) -> bytes:
        """SYNC0/1/2 then OPEN; returns the SYNC2 reply body (name, class, subclass)."""
        reply = b""
        for k, sync in enumerate(SYNC):
            self.send(sync)
            for body in self.packets(2.0):
                if body[0] == k:
                    reply = body
                    break
            else:
                raise AssertionError(f"no reply to SYNC{k}")
        self.send(OPEN)
        return reply

    def set_pose(self, x_mm: float, y_mm: float, th_deg: float) -> None:
        """SIM_SET_POSE (224): argument type byte, then int32 x, y, th little-endian."""
        self.send(packet(bytes([224, 0x2B]) + struct.pack("<iii", round(x_mm), round(y_mm),
                                                          round(th_deg))))

    def sim_stat(self) -> SimStat:
        """SIM_STAT (237, argument 1) -> the SIMSTAT packet (0x62): the true pose."""
        self.send(int_command(237, 1))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            for body in self.packets(0.2):
                if body[0] == 0x62:
                    p = body[1:]
                    p = p[p.index(0) + 1:]
                    p = p[p.index(0) + 1:]  # two NUL-terminated strings
                    (flags,) = struct.unpack_from("<I", p, 0)
                    x, y, _z, th = struct.unpack_from("<iiii", p, 4 + 6)
                    ex, ey, eth = struct.unpack_from("<iii", p, 4 + 6 + 16 + 16)
                    return SimStat(float(x), float(y), float(th), bool(flags & 0b100),
                                   (ex / 10e6, ey / 10e6, eth / 10e6))
        raise AssertionError("no SIMSTAT (0x62) reply to SIM_STAT")

    def latest_sonar(self, seconds: float, n_discs: int = 16) -> dict[int, int]:
        """Raw sonar ranges (SIP units) per disc, the latest within seconds (ARCOS.md 6:
        the sonar count byte then (disc, range LE16) triples after the fixed SIP fields)."""
        from p2dx_bridge.sip import decode_sip_payload  # decoding only: the server made the bytes

        latest: dict[int, int] = {}
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            for body in self.packets(0.1):
                if body[0] in (0x32, 0x33):
                    sip = decode_sip_payload(body[0], body[1:])
                    for reading in sip.sonar:
                        latest[reading.number] = reading.raw_range
            self.send(PULSE)
        return latest

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.send(CLOSE)
        self.sock.close()
