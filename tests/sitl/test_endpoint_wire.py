"""The SITL's fast MAVLink framing is byte-identical to pymavlink's; URLs parse as pymavlink's."""

from __future__ import annotations

import random
from typing import Any

import pytest

from auv_common.wire import Encoder, decode_datagram
from sitl.links import LinkUrlError, TcpLink, parse_url
from tests.support.sitl_harness import mavlink

# Every message type the SITL packs, with a generator of field values in declared order.
_CASES = {
    "HEARTBEAT": lambda r: (12, 3, r.randrange(256), r.randrange(2**32), 4, 3),
    "SYS_STATUS": lambda r: (
        *(r.randrange(2**32) for _ in range(3)),
        r.randrange(1000),
        r.randrange(65535),
        -1,
        -1,
        0,
        r.randrange(65535),
        0,
        0,
        0,
        0,
    ),
    "ATTITUDE": lambda r: (r.randrange(2**32), *(r.uniform(-1, 1) for _ in range(6))),
    "SCALED_PRESSURE2": lambda r: (r.randrange(2**32), r.uniform(900, 3000), 0.0, 1500, 0),
    "VFR_HUD": lambda r: (r.uniform(0, 3), r.uniform(0, 3), 0, 0, r.uniform(-50, 0), 0.1),
    "GLOBAL_POSITION_INT": lambda r: (
        r.randrange(2**32),
        415242000,
        -706711000,
        r.randrange(-50000, 0),
        r.randrange(-50000, 0),
        150,
        0,
        r.randrange(-100, 100),
        0,
    ),
    "SERVO_OUTPUT_RAW": lambda r: (r.randrange(2**32), 0, *(r.randrange(65536) for _ in range(16))),
    "SYSTEM_TIME": lambda r: (r.randrange(2**63), r.randrange(2**32)),
    "COMMAND_ACK": lambda r: (183, 0, 0, 0, 1, 191),
    "MESSAGE_INTERVAL": lambda r: (30, r.choice((-1, 0, 50000))),
    "SET_POSITION_TARGET_LOCAL_NED": lambda r: (
        r.randrange(2**32),
        1,
        191,
        1,
        3579,
        0.0,
        0.0,
        r.uniform(0, 100),
        *([0.0] * 8),
    ),
}


def _cls(name: str) -> type:
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


@pytest.mark.parametrize("name", sorted(_CASES))
def test_fast_encoder_bytes_equal_pymavlink_pack(name: str) -> None:
    rng = random.Random(name)
    enc = Encoder(1, 1)
    mav = mavlink.MAVLink(None, 1, 1)
    cls = _cls(name)
    for _ in range(50):
        fields = _CASES[name](rng)
        ours = enc.pack(cls, *fields)
        theirs = cls(*fields).pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        assert ours == theirs


def test_fast_encoder_sequence_wraps_and_all_zero_payload_keeps_one_byte() -> None:
    enc = Encoder(1, 1)
    frames = [enc.pack(mavlink.MAVLink_system_time_message, 0, 0) for _ in range(257)]
    assert [f[4] for f in frames[254:257]] == [254, 255, 0]
    assert frames[0][1] == 1  # payload length: one zero byte, as MAVLink 2 requires
    parser = mavlink.MAVLink(None, 255, 190)
    assert parser.decode(bytearray(frames[0])).time_boot_ms == 0


def test_decode_datagram_decodes_each_whole_frame_and_names_a_bad_crc() -> None:
    enc = Encoder(1, 191)
    one = enc.pack(mavlink.MAVLink_command_long_message, 1, 1, 183, 0, 9, 1600, 0, 0, 0, 0, 0)
    two = one + enc.pack(mavlink.MAVLink_heartbeat_message, 18, 8, 0, 0, 4, 3)
    parser = mavlink.MAVLink(None, 1, 1)
    parser.robust_parsing = True
    (msg,) = decode_datagram(parser, one)
    assert msg.get_type() == "COMMAND_LONG" and msg.param2 == 1600
    assert [m.get_type() for m in decode_datagram(parser, two)] == ["COMMAND_LONG", "HEARTBEAT"]
    bad = bytearray(one)
    bad[-1] ^= 0xFF
    (msg,) = decode_datagram(parser, bytes(bad))
    assert msg.get_type() == "BAD_DATA" and "CRC" in msg.reason
    assert parser.buf_len() == 0


def _fresh_parser() -> Any:
    parser = mavlink.MAVLink(None, 1, 1)
    parser.robust_parsing = True
    return parser


def test_decode_datagram_gives_what_parse_buffer_gives() -> None:
    """Several frames with a bad CRC between good ones, a frame with a string (STATUSTEXT,
    not on the plain path), a frame cut short: the same messages, fields and leftovers as
    pymavlink's own parser."""
    enc = Encoder(1, 191)
    cmd = enc.pack(mavlink.MAVLink_command_long_message, 1, 1, 183, 0, 9, 1600, 0, 0, 0, 0, 0)
    bad = bytearray(enc.pack(mavlink.MAVLink_heartbeat_message, 18, 8, 0, 0, 4, 3))
    bad[-2] ^= 0x55
    text = bytes(mavlink.MAVLink_statustext_message(6, b"hello").pack(mavlink.MAVLink(None, 1, 1)))
    att = enc.pack(mavlink.MAVLink_attitude_message, 1234, 0.1, -0.2, 0.3, 0.0, 0.01, 0.0)
    for data in (cmd + bytes(bad) + text + att, att + cmd[:-3], b"\x00" + cmd):
        ours, theirs = _fresh_parser(), _fresh_parser()
        got = decode_datagram(ours, data)
        want = theirs.parse_buffer(data) or []
        assert [m.get_type() for m in got] == [m.get_type() for m in want]
        assert [m.to_dict() for m in got] == [m.to_dict() for m in want]
        assert ours.buf_len() == theirs.buf_len()


@pytest.mark.parametrize(
    ("text", "mode", "host", "port"),
    [
        ("udpin:127.0.0.1:14560", "in", "127.0.0.1", 14560),
        ("udp:0.0.0.0:14550", "in", "0.0.0.0", 14550),
        ("udpout:localhost:14550", "out", "127.0.0.1", 14550),
        ("tcpin:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
    ],
)
def test_parse_url_accepts_pymavlink_udp_and_tcp_forms(
    text: str, mode: str, host: str, port: int
) -> None:
    url = parse_url(text)
    assert (url.mode, url.host, url.port) == (mode, host, port)


@pytest.mark.parametrize(
    "text",
    [
        "tcp:127.0.0.1:5760",
        "udpin:127.0.0.1",
        "udpin:127.0.0.1:0",
        "udpin::14550",
        "udpout:host:x",
        "udpout:example.org:14550",
        "/dev/ttyACM0",
        "serial:/dev/ttyACM0",
    ],
)
def test_parse_url_rejects_what_it_cannot_open(text: str) -> None:
    with pytest.raises(LinkUrlError):
        parse_url(text)


def test_crc_without_fastcrc_gives_the_same_checksum() -> None:
    from auv_common.wire import _crc_fast, _crc_slow

    data = bytes(range(200))
    expected = mavlink.x25crc(data + bytes((42,))).crc
    assert _crc_slow(data, 42) == _crc_fast(data, 42) == expected


def test_a_tcp_client_that_stops_reading_loses_whole_writes_past_the_bound_not_frames() -> None:
    """The SITL's TCP server with a client that reads nothing: what waits is bounded
    (``max_buffered_bytes``), the writes beyond it are lost and counted, and what the client
    reads afterwards is whole frames only."""
    import contextlib
    import socket
    import time

    from auv_lab.processes import free_tcp_port

    port = free_tcp_port()
    link = TcpLink(parse_url(f"tcpin:127.0.0.1:{port}"), True, 1, 1)
    client = socket.create_connection(("127.0.0.1", port), timeout=5)
    try:
        for _ in range(100):  # accept (the server's socket is non-blocking)
            link.recv()
            if link.client is not None:
                break
        assert link.client is not None and link.clients == 1
        for sock, opt in ((client, socket.SO_RCVBUF), (link.client, socket.SO_SNDBUF)):
            sock.setsockopt(socket.SOL_SOCKET, opt, 8192)  # small kernel buffers: fills soon
        enc = Encoder(1, 1)
        frame = enc.pack(mavlink.MAVLink_heartbeat_message, 12, 3, 0, 0, 4, 3)
        writes = 0
        while link.send_errors == 0 and writes < 100_000:
            link.send(frame * 20)
            writes += 1
            assert len(link._out) <= link.max_buffered_bytes
        assert link.send_errors == 1 and writes > 10  # the socket's buffers took some first
        link.send(frame * 20)
        assert link.send_errors == 2
        kept = (writes + 1 - link.send_errors) * len(frame * 20)  # every write not lost
        client.settimeout(0.5)
        got = bytearray()
        deadline = time.monotonic() + 60.0
        while len(got) < kept and time.monotonic() < deadline:  # now the client reads
            link.send(b"")  # (the link writes what waits whenever it sends)
            with contextlib.suppress(TimeoutError):
                got += client.recv(65536)
        assert len(got) == kept  # whole writes, in order: every frame whole
        parser = mavlink.MAVLink(None)
        msgs = parser.parse_buffer(bytes(got)) or []
        assert len(msgs) == kept // len(frame)
        assert {m.get_type() for m in msgs} == {"HEARTBEAT"}
    finally:
        client.close()
        link.close()
