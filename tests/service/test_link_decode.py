"""The whole-frame fast decode (auv_common.wire.decode_plain) against pymavlink's."""

from __future__ import annotations

import random
from typing import Any

import pytest

from autopilot.link import Link, mavlink
from auv_common.wire import PLAIN_TYPES, decode_plain

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _random_message(cls: Any, rng: random.Random) -> Any:
    """An instance of ``cls`` with random field values (zeros now and then: MAVLink 2 cuts
    trailing zero bytes, which the decoder must pad back)."""
    values = []
    for ftype in cls.fieldtypes:
        if rng.random() < 0.3:
            values.append(0)
        elif ftype in ("float", "double"):
            values.append(rng.uniform(-1e6, 1e6))
        else:
            values.append(rng.randint(*_INT_RANGES[ftype]))
    return cls(*values)


def _pymavlink(frame: bytes) -> Any:
    parser = mavlink.MAVLink(None, 1, 191)
    return parser.decode(bytearray(frame))


def _same(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    assert vars(a.get_header()) == vars(b.get_header())
    fields = {k: v for k, v in vars(a).items() if k != "_header"}
    assert fields == {k: v for k, v in vars(b).items() if k != "_header"}


def test_every_plain_message_type_decodes_as_pymavlink_decodes_it() -> None:
    rng = random.Random(7)
    enc = mavlink.MAVLink(None, 42, 7)
    assert len(PLAIN_TYPES) > 100  # most of the dialect, the lockstep frame's five included
    for name in ("ATTITUDE", "SCALED_PRESSURE2", "SERVO_OUTPUT_RAW", "SYSTEM_TIME"):
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") in PLAIN_TYPES
    for cls in PLAIN_TYPES.values():
        for _ in range(3):
            frame = bytes(_random_message(cls, rng).pack(enc))
            got = decode_plain(frame)
            assert got is not None, cls.msgname
            _same(got, _pymavlink(frame))


def test_compat_flags_are_kept_in_the_header_as_pymavlink_keeps_them() -> None:
    from pymavlink.generator.mavcrc import x25crc

    enc = mavlink.MAVLink(None, 1, 1)
    cls = mavlink.MAVLink_attitude_message
    frame = bytearray(cls(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(enc))
    frame[3] = 1  # a compat flag (ignorable by definition), CRC made right again
    crc = x25crc(bytes(frame[1:-2]))
    crc.accumulate(bytes((cls.crc_extra,)))
    frame[-2:] = crc.crc.to_bytes(2, "little")
    got = decode_plain(bytes(frame))
    assert got is not None and got.get_header().compat_flags == 1
    _same(got, _pymavlink(bytes(frame)))


def test_frames_it_does_not_take_are_left_to_pymavlink() -> None:
    enc = mavlink.MAVLink(None, 1, 1)
    text = bytes(mavlink.MAVLink_statustext_message(6, b"hello").pack(enc))
    assert decode_plain(text) is None  # a string field
    att = bytearray(mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(enc))
    att[-1] ^= 0xFF
    assert decode_plain(bytes(att)) is None  # bad CRC: pymavlink names it
    signed = bytearray(mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(enc))
    signed[2] = mavlink.MAVLINK_IFLAG_SIGNED
    assert decode_plain(bytes(signed)) is None


@pytest.mark.parametrize("corrupt", [False, True])
def test_a_datagram_gives_the_same_messages_and_counts_as_the_byte_wise_parser(
    corrupt: bool,
) -> None:
    enc = mavlink.MAVLink(None, 1, 1)
    frames = [
        mavlink.MAVLink_command_ack_message(183, 0, 0, 0, 1, 191).pack(enc),
        mavlink.MAVLink_attitude_message(1000, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03).pack(enc),
        mavlink.MAVLink_statustext_message(6, b"Barometer calibration complete").pack(enc),
        mavlink.MAVLink_system_time_message(0, 1000).pack(enc),
    ]
    if corrupt:
        frames[1] = frames[1][:-1] + bytes([frames[1][-1] ^ 0xFF])
    fast: list = []
    link = Link("udpin:127.0.0.1:0", on_message=lambda m, t: fast.append(m))
    link.feed_datagram(b"".join(frames))
    slow = mavlink.MAVLink(None, 1, 191)
    slow.robust_parsing = True
    ref = [m for m in slow.parse_buffer(b"".join(frames)) if m.get_type() != "BAD_DATA"]
    assert [m.get_type() for m in fast] == [m.get_type() for m in ref]
    for a, b in zip(fast, ref, strict=True):
        _same(a, b)
    assert link.stats.get("bad_data", 0) == (1 if corrupt else 0)
