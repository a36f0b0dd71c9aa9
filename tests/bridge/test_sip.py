"""SIP encoding/decoding: layouts with 0 and N sonar readings, tails, validation."""

from __future__ import annotations

import dataclasses
import random

import pytest

from p2dx_bridge import (
    Frame,
    ProtocolError,
    Sip,
    SipTail,
    SonarReading,
    decode_sip,
    decode_sip_payload,
    encode_frame,
    encode_sip,
)
from p2dx_bridge.sip import sip_payload

SIP_MOVING_HEX = (
    "FA FB 2C 33 A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 02 03 DD 15 0C 4D"
    " 3A 00 00 00 FF FF 82 00 00 00 00 00 00 00 00 81 00 C2 0B"
)



@pytest.fixture(autouse=True)
def _c_sip(monkeypatch: pytest.MonkeyPatch) -> None:
    """The built C SIP codec in place, even where P2DX_PURE_PYTHON=1 turned it off."""
    from p2dx_bridge import framing
    from p2dx_bridge import sip as sip_module
    from p2dx_records.accel import built

    c_framing = built("p2dx_bridge._framing")
    if framing.FRAMING.in_use or c_framing is None:
        return
    c_framing.bind_sip(sip_module.Sip, sip_module.SonarReading, sip_module.SipTail.ARCOS,
                       sip_module.SipTail.P2OS)
    monkeypatch.setattr(sip_module, "_c_sip_decode", c_framing.sip_decode)

def _sip(**changes: object) -> Sip:
    base = Sip(0x32, 0, 0, 0, 0, 0, 130, 0, 0, 0x1F, 0, (), 7, 1, 2, 0xFF, 0xFF)
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def test_reference_sip_fields() -> None:
    wire = bytes.fromhex(SIP_MOVING_HEX)
    sip = decode_sip(Frame(wire[3], wire[4:-2]))
    assert (sip.xpos, sip.ypos, sip.thpos) == (1190, 0x7DAD, 1024)
    assert (sip.lvel, sip.rvel, sip.battery, sip.flags) == (200, 200, 130, 0x1F)
    assert sip.sonar == (SonarReading(3, 5597), SonarReading(12, 14925))
    assert (sip.digin, sip.digout, sip.battery_x10, sip.temperature) == (0xFF, 0xFF, 130, -127)
    assert sip.tail is SipTail.ARCOS
    assert sip.motors_enabled and sip.sonar_enabled


@pytest.mark.parametrize(("tail", "count"), [(SipTail.ARCOS, 38), (SipTail.P2OS, 27)])
def test_zero_sonar_layout(tail: SipTail, count: int) -> None:
    wire = encode_sip(_sip(tail=tail))
    assert wire[2] == count
    assert len(wire) == count + 3
    assert wire[22] == 0  # SONAR COUNT
    assert wire[23] == 7  # GRIP_STATE right after the count
    assert wire[24] == 1  # ANPORT
    assert decode_sip(Frame(wire[3], wire[4:-2])) == _sip(tail=tail)


@pytest.mark.parametrize("n", [1, 5, 16, 32])
def test_n_sonar_layout(n: int) -> None:
    readings = tuple(SonarReading(i % 16, 1000 + i) for i in range(n))
    wire = encode_sip(_sip(sonar=readings))
    assert wire[2] == 38 + 3 * n
    assert wire[22] == n
    assert wire[23:26] == bytes((0, 0xE8, 0x03))
    assert wire[23 + 3 * n] == 7
    assert decode_sip(Frame(wire[3], wire[4:-2])).sonar == readings


def test_uc_time_read_and_flags3_ignored() -> None:
    payload = encode_sip(_sip())[4:-2]
    # uC TIME 0x12345678 ms (u32 little-endian, ARCOS.md §4.1) + FLAGS3
    extended = payload + bytes.fromhex("78 56 34 12") + bytes(4)
    sip = decode_sip_payload(0x32, extended)
    assert sip.uc_time_ms == 0x12345678
    assert sip == _sip(uc_time_ms=0x12345678)
    assert decode_sip_payload(0x32, payload).uc_time_ms is None


def test_uc_time_encoded_after_state_of_charge() -> None:
    wire = encode_sip(_sip(uc_time_ms=1000))
    plain = encode_sip(_sip())
    assert wire[2] == plain[2] + 4
    assert wire[-6:-2] == bytes.fromhex("E8 03 00 00")


def test_p2os_with_partial_arcos_tail_is_p2os() -> None:
    payload = encode_sip(_sip())[4:-2]
    p2os_len = 19 + 5
    sip = decode_sip_payload(0x33, payload[: p2os_len + 10])
    assert sip.tail is SipTail.P2OS
    assert sip.battery_x10 == 0 and sip.temperature == -127


@pytest.mark.parametrize(
    ("payload_len", "match"),
    [(0, "fixed part"), (18, "fixed part"), (19 + 3, "tail truncated")],
)
def test_truncated(payload_len: int, match: str) -> None:
    payload = encode_sip(_sip())[4:-2]
    with pytest.raises(ProtocolError, match=match):
        decode_sip_payload(0x32, payload[:payload_len])


def test_sonar_list_truncated_and_count_too_large() -> None:
    payload = bytearray(encode_sip(_sip())[4:-2])
    payload[18] = 10
    with pytest.raises(ProtocolError, match="sonar list truncated"):
        decode_sip_payload(0x32, bytes(payload))
    payload[18] = 128
    with pytest.raises(ProtocolError, match="128"):
        decode_sip_payload(0x32, bytes(payload) + bytes(400))


def test_not_a_sip_type() -> None:
    with pytest.raises(ProtocolError, match="0x20"):
        decode_sip_payload(0x20, encode_sip(_sip())[4:-2])
    assert decode_sip_payload(0x30, encode_sip(_sip())[4:-2]).packet_type == 0x30


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"xpos": 65536}, "xpos"),
        ({"thpos": 40000}, "thpos"),
        ({"lvel": -32769}, "lvel"),
        ({"battery": 256}, "battery"),
        ({"packet_type": 0x20}, "packet_type"),
        ({"temperature": -129}, "temperature"),
        ({"sonar": (SonarReading(0, 1),) * 128}, "128"),
        ({"tail": SipTail.P2OS, "rotvel": 5}, "rotvel"),
        ({"tail": SipTail.P2OS, "temperature": 20}, "P2OS"),
    ],
)
def test_validation(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        _sip(**changes)


def test_sonar_reading_validation() -> None:
    with pytest.raises(ProtocolError, match="65536"):
        SonarReading(0, 65536)
    with pytest.raises(ProtocolError, match="256"):
        SonarReading(256, 0)


def test_oversized_sip_rejected_by_encoder() -> None:
    sip = _sip(sonar=tuple(SonarReading(i % 16, i) for i in range(55)))
    with pytest.raises(ProtocolError, match="200"):
        encode_sip(sip)


SIP_STOPPED_HEX = (
    "FA FB 26 32 A6 04 AD 7D 00 04 C8 00 C8 00 82 00 00 00 00 1F 00 00 00 00 00 00 FF FF 82 00"
    " 00 00 00 00 00 00 00 81 00 5A E6"
)


def test_reference_sips_through_decoder_to_robot_units() -> None:
    """Both worked examples of ARCOS.md §8, fed as one byte stream, read back in mm and degrees."""
    from p2dx_bridge.framing import FrameDecoder
    from p2dx_bridge.params import params_for
    from p2dx_bridge.robot_state import RobotState

    frames = FrameDecoder().feed(bytes.fromhex(SIP_MOVING_HEX) + bytes.fromhex(SIP_STOPPED_HEX))
    assert [type(f).__name__ for f in frames] == ["Frame", "Frame"]
    moving, stopped = (decode_sip(f) for f in frames)  # type: ignore[arg-type]
    assert (moving.packet_type, stopped.packet_type) == (0x33, 0x32)
    assert stopped.sonar == () and stopped.tail is SipTail.ARCOS
    state = RobotState(params_for("p2dx"))
    state.update(_sip(), t=0.0)  # odometry at raw zero: the literal's pose is then absolute
    state.update(moving, t=0.1)
    assert state.x_mm == pytest.approx(999.6, abs=0.05)
    assert state.y_mm == pytest.approx(-499.8, abs=0.05)
    assert state.th_rad == pytest.approx(1.5708, abs=1e-3)
    assert (state.left_mm_s, state.right_mm_s) == (200.0, 200.0)
    assert state.battery_v == pytest.approx(13.0)
    assert state.ranges_mm[3] == pytest.approx(1500.0, abs=0.5)
    assert state.ranges_mm[12] == pytest.approx(4000.0, abs=0.5)
    state.update(stopped, t=0.2)
    assert state.x_mm == pytest.approx(999.6, abs=0.05)  # same position, no sonar change
    assert state.ranges_mm[3] == pytest.approx(1500.0, abs=0.5)


def test_sip_payload_writes_the_reference_sip_from_its_raw_values() -> None:
    """The one SIP layout from raw values (as the emulator calls it) gives ARCOS.md's bytes."""
    wire = bytes.fromhex(SIP_MOVING_HEX)
    fixed = (1190, 0x7DAD, 1024, 200, 200, 130, 0, 0, 0x1F, 0)
    tail = (0, 0, 0, 0xFF, 0xFF, 130, 0, 0, 0, 0, -127, 0)
    assert encode_frame(0x33, sip_payload(fixed, [(3, 5597), (12, 14925)], tail)) == wire


@pytest.mark.parametrize(
    ("fixed", "tail", "uc_time", "match"),
    [
        ((70000, 0, 0, 0, 0, 130, 0, 0, 0, 0), (0, 0, 0, 0xFF, 0), None, "out of range"),
        ((0, 0, 0, 0, 0, 130, 0, 0, 0, 0), (0, 0, 0, 0xFF, 0, 1), None, "tail of 6 values"),
        ((0, 0, 0, 0, 0, 130, 0, 0, 0, 0), (0, 0, 0, 0xFF, 0), 5, "needs the ARCOS tail"),
        ((0, 0, 0, 0, 0, 130, 0, 0, 0, 0), (0, 0, 0, 0xFF, 0, 0, 0, 0, 0, 0, -200, 0), None,
         "out of range"),
    ],
)
def test_sip_payload_refuses_what_no_sip_can_carry(fixed: tuple[int, ...], tail: tuple[int, ...],
                                                   uc_time: int | None, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        sip_payload(fixed, [], tail, uc_time)
    with pytest.raises(ProtocolError, match="128 sonar readings"):
        sip_payload((0, 0, 0, 0, 0, 130, 0, 0, 0, 0), [(0, 0)] * 128, (0, 0, 0, 0xFF, 0))


def test_sip_frame_writes_the_reference_sip_in_c_and_in_python() -> None:
    """The whole frame from raw values, in C (built by the install) and in the Python layout,
    is ARCOS.md's moving SIP."""
    from p2dx_bridge import sip as sip_module
    from p2dx_records.accel import built

    c_framing = built("p2dx_bridge._framing")
    assert c_framing is not None
    wire = bytes.fromhex(SIP_MOVING_HEX)
    fixed = (1190, 0x7DAD, 1024, 200, 200, 130, 0, 0, 0x1F, 0)
    tail = (0, 0, 0, 0xFF, 0xFF, 130, 0, 0, 0, 0, -127, 0)
    readings = [(3, 5597), (12, 14925)]
    assert c_framing.sip_frame(0x33, fixed, readings, tail, None) == wire
    assert sip_module.sip_frame(0x33, fixed, readings, tail) == wire
    assert sip_module._sip_frame_python(0x33, fixed, readings, tail) == wire


# (field, lowest, highest) of every value the layout carries: fixed, reading, tail, uC TIME
_FIXED_BOUNDS = [(0, 0xFFFF), (0, 0xFFFF), (-32768, 32767), (-32768, 32767), (-32768, 32767),
                 (0, 0xFF), (0, 0xFFFF), (-32768, 32767), (0, 0xFFFF), (0, 0xFF)]
_TAIL_BOUNDS = [(0, 0xFF)] * 5 + [(0, 0xFFFF), (0, 0xFF), (-32768, 32767), (0, 0xFFFF),
                                  (-32768, 32767), (-128, 127), (-128, 127)]


def _random_layout(rng: random.Random) -> tuple[int, tuple[int, ...], list[tuple[int, int]],
                                                  tuple[int, ...], int | None]:
    fixed = tuple(rng.randint(lo, hi) for lo, hi in _FIXED_BOUNDS)
    sonar = [(rng.randint(0, 0xFF), rng.randint(0, 0xFFFF)) for _ in range(rng.randint(0, 40))]
    arcos = rng.random() < 0.7
    tail = tuple(rng.randint(lo, hi) for lo, hi in (_TAIL_BOUNDS if arcos else _TAIL_BOUNDS[:5]))
    uc = rng.randint(0, 0xFFFFFFFF) if arcos and rng.random() < 0.6 else None
    return rng.randint(0x30, 0x3F), fixed, sonar, tail, uc


def test_sip_frame_in_c_is_the_python_layout_on_random_values() -> None:
    from p2dx_bridge import sip as sip_module

    rng = random.Random(11)
    for _ in range(3000):
        args = _random_layout(rng)
        assert sip_module.sip_frame(*args) == sip_module._sip_frame_python(*args)


def test_sip_frame_in_c_refuses_each_field_out_of_range_as_the_python_layout_does() -> None:
    """One field one past its bound (each field, both ends): both raise ProtocolError; and
    the counts, tails and uC TIME no SIP can carry."""
    from p2dx_bridge import sip as sip_module

    rng = random.Random(12)
    fixed = _random_layout(random.Random(1))[1]
    tail = tuple(0 for _ in _TAIL_BOUNDS)
    cases = []
    for i, (lo, hi) in enumerate(_FIXED_BOUNDS):
        for bad in (lo - 1, hi + 1):
            cases.append((0x32, fixed[:i] + (bad,) + fixed[i + 1:], [], tail, None))
    for i, (lo, hi) in enumerate(_TAIL_BOUNDS):
        for bad in (lo - 1, hi + 1):
            cases.append((0x32, fixed, [], tail[:i] + (bad,) + tail[i + 1:], 7))
    cases += [(0x32, fixed, [(256, 0)], tail, None), (0x32, fixed, [(0, -1)], tail, None),
              (0x32, fixed, [], tail, 1 << 32), (0x32, fixed, [], tail, -1),
              (0x32, fixed, [(0, 0)] * 128, tail, None),  # more readings than 127
              (0x32, fixed, [(0, 0)] * 56, tail, None),  # a count byte over 200
              (0x32, fixed, [], tail[:5], 3), (0x32, fixed, [], tail[:6], None),
              (0x132, fixed, [], tail, None)]
    rng.shuffle(cases)
    for args in cases:
        with pytest.raises(ProtocolError):
            sip_module.sip_frame(*args)
        with pytest.raises(ProtocolError):
            sip_module._sip_frame_python(*args)


def test_the_c_sip_decoder_is_built_and_decodes_the_reference_sip() -> None:
    from p2dx_bridge import sip as sip_module

    assert sip_module._c_sip_decode is not None
    wire = bytes.fromhex(SIP_MOVING_HEX)
    got = sip_module._c_sip_decode(wire[3], wire[4:-2])
    assert got == sip_module._decode_sip_payload_python(wire[3], wire[4:-2])
    assert (got.xpos, got.ypos, got.thpos, got.lvel, got.flags) == (1190, 0x7DAD, 1024, 200, 0x1F)
    assert got.sonar == (SonarReading(3, 5597), SonarReading(12, 14925))
    assert got.tail is SipTail.ARCOS and got.temperature == -127


def test_the_c_sip_decoder_gives_the_python_records_on_random_bodies() -> None:
    """Random SIPs of both tails, with and without uC TIME, with trailing bytes, and every
    truncation of some: the same record (fields, types, tail member), or both refuse."""
    from p2dx_bridge import sip as sip_module

    rng = random.Random(13)
    decoded = refused = 0
    for _ in range(2000):
        packet_type, fixed, sonar, tail, uc = _random_layout(rng)
        body = sip_payload(fixed, sonar, tail, uc) + bytes(rng.getrandbits(8)
                                                            for _ in range(rng.choice((0, 0, 3))))
        cuts = [len(body)] + ([rng.randint(0, len(body))] if rng.random() < 0.3 else [])
        for cut in cuts:
            kind = rng.choice((packet_type, packet_type, 0x20, 0x40))
            part = body[:cut]
            try:
                want = sip_module._decode_sip_payload_python(kind, part)
            except ProtocolError:
                assert sip_module._c_sip_decode(kind, part) is None
                with pytest.raises(ProtocolError):
                    decode_sip_payload(kind, part)
                refused += 1
                continue
            got = sip_module._c_sip_decode(kind, part)
            assert got == want and type(got) is Sip and got.tail is want.tail
            assert all(type(r) is SonarReading for r in got.sonar)
            assert hash(got) == hash(want)
            decoded += 1
    assert decoded > 1000 and refused > 100


def test_a_sip_decoded_in_c_is_frozen() -> None:
    wire = bytes.fromhex(SIP_MOVING_HEX)
    sip = decode_sip_payload(wire[3], wire[4:-2])
    with pytest.raises(dataclasses.FrozenInstanceError):
        sip.xpos = 3  # type: ignore[misc]
    assert dataclasses.replace(sip, xpos=3).xpos == 3


def test_bind_sip_refuses_what_is_not_a_slotted_record() -> None:
    """The C decoder fills record slots directly, so it takes only slotted dataclasses with
    the SIP's fields; a refused binding leaves the bound one in place."""
    from p2dx_bridge import _framing

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        number: int
        raw_range: int

    for sip_type, reading_type in ((int, SonarReading), (Sip, NoSlots), (SonarReading, Sip)):
        with pytest.raises(TypeError):
            _framing.bind_sip(sip_type, reading_type, SipTail.ARCOS, SipTail.P2OS)
    wire = bytes.fromhex(SIP_MOVING_HEX)
    assert type(_framing.sip_decode(wire[3], wire[4:-2])) is Sip
