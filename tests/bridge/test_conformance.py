"""ARCOS.md §10 conformance cases against the emulator over a real pty, with the literal wire
bytes of ARCOS.md (not produced by our encoder)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator

import pytest

from p2dx_bridge.config_packet import decode_config
from p2dx_bridge.sync import decode_sync2
from sim_device.emulator import EmulatorSettings
from sim_device.serve import Server
from tests.support.emulated import running_emulator
from tests.support.rawclient import (
    CLOSE_BARE,
    CLOSE_INT1,
    CONFIG_1,
    DIGOUT_CLEAR_ALL,
    DIGOUT_SET_1,
    ENABLE_0,
    ENABLE_1,
    HEAD_M90,
    OPEN_BARE,
    OPEN_INT1,
    POLLING_BAD_ADD,
    POLLING_NO_NUL,
    POLLING_NUL,
    PULSE,
    RVEL_M15,
    RVEL_P15,
    SYNC0,
    SYNC1,
    SYNC2,
    VEL2_M1_P5,
    VEL_200,
    RawClient,
)


@pytest.fixture
def served() -> Iterator[Server]:
    with running_emulator(EmulatorSettings(world="open_room", angular_dynamics=False)) as server:
        yield server


@pytest.fixture
def client(served: Server) -> Iterator[RawClient]:
    c = RawClient(served.pty_path)
    yield c
    c.close()


def _open(client: RawClient, form: bytes = OPEN_INT1) -> None:
    client.handshake()
    client.write(form)
    if client.expect(1.0, lambda f: f.packet_id in (0x32, 0x33)) is None:
        raise AssertionError("no SIP after OPEN")


def test_handshake_echoes_exact_bytes(client: RawClient) -> None:
    client.write(SYNC0)
    assert client.expect(1.0, lambda f: True).wire == bytes.fromhex("FA FB 03 00 00 00")
    client.write(SYNC1)
    assert client.expect(1.0, lambda f: True).wire == bytes.fromhex("FA FB 03 01 00 01")
    client.write(SYNC2)
    reply = client.expect(1.0, lambda f: True)
    assert reply.packet_id == 2
    info = decode_sync2(reply)
    assert info.robot_class == "Pioneer"
    assert info.subclass.lower() == "p2dx"


def test_out_of_order_sync_does_not_connect(client: RawClient) -> None:
    client.write(SYNC1)
    client.write(SYNC2)
    assert client.pump(0.4) == []  # neither echoed nor answered
    client.handshake()  # a clean sequence afterwards works


def test_no_sip_before_open_then_period(client: RawClient) -> None:
    client.handshake()
    assert [f for f in client.pump(0.6) if f.packet_id in (0x32, 0x33)] == []
    client.write(OPEN_BARE)
    client.pump(2.0)
    times = [t for t, f in client.frames if f.packet_id in (0x32, 0x33)]
    assert len(times) >= 15
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert 0.08 <= statistics.median(gaps) <= 0.12
    # the median holds the 100 ms cycle; a single late SIP on a loaded 2-core machine is the
    # scheduler's, so the worst gap only has to stay well below the 2 s watchdog
    assert max(gaps) < 0.5


def test_open_with_int_argument_starts_sips(client: RawClient) -> None:
    _open(client, OPEN_INT1)


def test_garbage_then_bad_checksum_then_valid(client: RawClient, served: Server) -> None:
    _open(client)
    client.write(ENABLE_1)
    bad_vel_200 = bytes.fromhex("FA FB 06 0B 3B C8 00 D3 3C")
    client.write(b"WMS2\r" + bytes([0x13, 0xFA, 0x00, 0x77]) + bad_vel_200)
    client.write(bytes.fromhex("FA FB 06 0B 3B 64 00 6F 3B"))  # VEL 100: 0x0B3B + 0x6400 = 0x6F3B
    sips = client.sips(1.6)  # < 2 s: the watchdog must not interfere
    speeds = [(s.lvel + s.rvel) / 2 for s in sips[-3:]]
    assert all(95 <= v <= 105 for v in speeds), speeds


def test_motor_enable_state(client: RawClient) -> None:
    _open(client)
    client.write(VEL_200)
    sips = client.sips(0.8)
    assert all(s.flags & 1 == 0 for s in sips)
    assert all(s.lvel == 0 and s.rvel == 0 for s in sips)
    client.write(ENABLE_1)
    client.write(VEL_200)
    sips = client.sips(2.0)
    assert sips[-1].flags & 1 == 1
    assert sips[-1].lvel > 150 and sips[-1].rvel > 150
    client.write(ENABLE_0)
    sips = client.sips(2.0)
    assert sips[-1].flags & 1 == 0
    assert sips[-1].lvel == 0 and sips[-1].rvel == 0


def test_watchdog_stops_and_pulse_resumes(client: RawClient, served: Server) -> None:
    _open(client)
    client.write(ENABLE_1)
    client.write(VEL_200)
    sips = client.sips(1.5)
    assert sips[-1].lvel > 150
    sips = client.sips(2.6)  # silence
    assert sips, "SIPs must continue while the watchdog holds the wheels"
    assert sips[-1].lvel == 0 and sips[-1].rvel == 0
    client.write(PULSE)
    sips = client.sips(1.5)
    assert sips[-1].lvel > 150, "velocity returns toward the last setpoint"


def test_negative_rvel_via_argnint(client: RawClient) -> None:
    _open(client)
    client.write(ENABLE_1)
    client.write(RVEL_M15)
    sips = client.sips(1.5)
    assert sips[-1].rotvel == -150  # 0.1 deg/s units
    client.write(RVEL_P15)
    sips = client.sips(1.5)
    assert sips[-1].rotvel == 150


def test_vel2_packed_negative(client: RawClient) -> None:
    _open(client)
    client.write(ENABLE_1)
    client.write(VEL2_M1_P5)
    sips = client.sips(1.5)
    assert sips[-1].lvel == -20
    assert sips[-1].rvel == 100


def test_digout_packed(client: RawClient) -> None:
    _open(client)
    client.write(DIGOUT_CLEAR_ALL)
    assert client.sips(0.4)[-1].digout == 0x00
    client.write(DIGOUT_SET_1)
    assert client.sips(0.4)[-1].digout == 0x01


def test_negative_head_turns_to_270(client: RawClient) -> None:
    _open(client)
    client.write(ENABLE_1)
    client.write(HEAD_M90)
    sips = client.sips(3.5)
    th = sips[-1].thpos % 4096
    assert abs(th - 3072) <= 12  # 270 deg = 3072 units, within ~1 deg


def test_close_returns_to_wait(client: RawClient) -> None:
    for form in (CLOSE_BARE, CLOSE_INT1):
        _open(client)
        client.write(ENABLE_1)
        client.pump(0.3)
        client.write(form)
        client.pump(0.15)
        assert [f for f in client.pump(0.4) if f.packet_id in (0x32, 0x33)] == []
        client.write(SYNC0)
        assert client.expect(1.0, lambda f: True).wire == SYNC0
        client.write(SYNC1)
        client.expect(1.0, lambda f: True)
        client.write(SYNC2)
        client.expect(1.0, lambda f: True)
        client.write(OPEN_BARE)
        sips = client.sips(0.5)
        assert sips and sips[-1].flags & 1 == 0  # motors come back disabled
        client.write(CLOSE_INT1)
        client.pump(0.3)


@pytest.mark.parametrize("form", [bytes.fromhex("FA FB 03 12 00 12"), CONFIG_1])
def test_config_reply(client: RawClient, form: bytes) -> None:
    _open(client)
    client.write(form)
    f = client.expect(1.0, lambda fr: fr.packet_id == 0x20)
    assert f is not None
    cfg = decode_config(f)
    assert cfg.sip_cycle == 100
    assert cfg.watchdog == 2000
    assert cfg.subtype.lower() == "p2dx"
    assert cfg.autobaud != 2  # a pty cannot switch baud
    assert len([fr for fr in client.pump(0.3) if fr.packet_id == 0x20]) == 0  # exactly one


def test_sonar_off_gives_zero_count(client: RawClient) -> None:
    _open(client)
    client.write(bytes.fromhex("FA FB 06 1C 3B 00 00 1C 3B"))  # SONAR 0
    client.pump(0.3)
    frames = [f for f in client.pump(0.5) if f.packet_id in (0x32, 0x33)]
    assert frames
    for f in frames:
        wire = f.wire
        assert wire[2] == 42  # ARCOS tail through STATE OF CHARGE, then uC TIME (4 bytes)
        assert wire[22] == 0  # COUNT
        # GRIP_STATE at offset 23, then ANPORT, ANALOG, DIGIN (0xFF)
        assert wire[26] == 0xFF


def test_uc_time_counts_the_sip_cycle(client: RawClient) -> None:
    """uC TIME (ARCOS.md §4.1, bytes k+16..k+19, u32 little-endian ms) advances by the 100 ms
    SIP cycle: the host's robot clock reads it."""
    _open(client)
    frames = [f for f in client.pump(1.0) if f.packet_id in (0x32, 0x33)]
    times = []
    for f in frames:
        wire = f.wire
        k = 23 + 3 * wire[22]
        times.append(int.from_bytes(wire[k + 16:k + 20], "little"))
    assert len(times) >= 3
    assert all(b - a == 100 for a, b in zip(times, times[1:], strict=False))


def test_sonar_readings_layout(client: RawClient) -> None:
    _open(client)
    frames = [f for f in client.pump(1.5) if f.packet_id in (0x32, 0x33)]
    total = 0
    for f in frames[1:]:
        wire = f.wire
        n = wire[22]
        total += n
        assert wire[2] == 42 + 3 * n
        discs = [wire[23 + 3 * i] for i in range(n)]
        assert all(0 <= d <= 15 for d in discs)
        assert len(set(discs)) == len(discs)
        for i in range(n):
            raw = wire[24 + 3 * i] | (wire[25 + 3 * i] << 8)
            assert 100 <= raw * 0.268 <= 5000.5
    assert 3 * len(frames[1:]) <= total <= 7 * len(frames[1:])


def test_polling_strings(client: RawClient, served: Server) -> None:
    _open(client)
    client.write(POLLING_NUL)
    client.pump(0.2)
    assert served.emu.sonar.sequence_1based == b"\x01\x02"
    client.write(POLLING_BAD_ADD)  # odd byte added instead of XORed: rejected
    client.pump(0.2)
    assert served.emu.sonar.sequence_1based == b"\x01\x02"
    client.write(POLLING_NO_NUL)
    client.pump(0.2)
    assert served.emu.sonar.sequence_1based == b"\x01\x04"
    sips = client.sips(1.0)
    discs = {r.number for s in sips for r in s.sonar}
    assert discs <= {0, 3}


def test_tcp_front_end_and_second_client() -> None:
    from sim_device.serve import ServeOptions

    tcp_only = ServeOptions(pty=False, tcp=("127.0.0.1", 0))
    with running_emulator(EmulatorSettings(world="open_room"), tcp_only) as srv:
        for _ in range(2):
            c = RawClient(tcp=("127.0.0.1", srv.tcp_port))
            try:
                _open(c)
                c.write(CLOSE_INT1)
                c.pump(0.1)
            finally:
                c.close()
            time.sleep(0.1)
