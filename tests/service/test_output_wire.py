"""Elevator encodings as they appear on the wire, and what the link does with garbage."""

from __future__ import annotations

import asyncio
import math
import os
import socket

import pytest

from autopilot.config import OutputConfig
from autopilot.link import Link, mavlink
from autopilot.output import make_output
from auv_common.pwm import PwmMap
from auv_common.wire import parse_url

DEG = math.pi / 180


class Capture:
    """A sender that packs each message as the link would and decodes it back."""

    def __init__(self) -> None:
        self.msgs: list = []
        self.parser = mavlink.MAVLink(None, 0, 0)

    def _wire(self, msg, sysid: int, compid: int) -> None:
        buf = msg.pack(mavlink.MAVLink(None, sysid, compid))
        self.msgs.append(self.parser.decode(bytearray(buf)))

    def send(self, msg) -> None:
        self._wire(msg, 1, 191)

    def send_as(self, msg, sysid: int, compid: int) -> None:
        self._wire(msg, sysid, compid)


def test_do_set_servo_carries_servo_number_and_mapped_pwm() -> None:
    cap = Capture()
    out = make_output(cap, OutputConfig(), (1, 1), 20 * DEG)
    sent = out.command(10 * DEG)
    m = cap.msgs[-1]
    assert m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_SERVO
    assert (m.target_system, m.target_component) == (1, 1)
    assert m.param1 == 9 and m.param2 == 1700
    assert math.isclose(sent.angle_rad, 10 * DEG)


def test_reversed_servo_and_clamp_to_the_tighter_limit() -> None:
    cap = Capture()
    cfg = OutputConfig(pwm=PwmMap(reversed=True))
    out = make_output(cap, cfg, (1, 1), 10 * DEG)  # controller limit tighter than the servo
    sent = out.command(30 * DEG)
    assert cap.msgs[-1].param2 == 1300  # clamped to +10 deg, reversed: below trim
    assert math.isclose(sent.angle_rad, 10 * DEG)


def test_rc_override_is_sent_as_the_gcs_sysid_and_ignores_other_channels() -> None:
    cap = Capture()
    cfg = OutputConfig(form="rc_override", rc_channel=9, gcs_sysid=255, gcs_compid=190)
    make_output(cap, cfg, (1, 1), 20 * DEG).command(-20 * DEG)
    m = cap.msgs[-1]
    assert m.get_type() == "RC_CHANNELS_OVERRIDE"
    assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)
    assert m.chan9_raw == 1100
    others = [getattr(m, f"chan{i}_raw") for i in range(1, 19) if i != 9]
    assert set(others) == {65535}


def test_do_set_actuator_is_normalized_with_nan_elsewhere() -> None:
    cap = Capture()
    cfg = OutputConfig(form="actuator", actuator_index=1)
    sent = make_output(cap, cfg, (1, 1), 20 * DEG).command(5 * DEG)
    m = cap.msgs[-1]
    assert m.command == mavlink.MAV_CMD_DO_SET_ACTUATOR
    assert math.isclose(m.param1, 0.25, rel_tol=1e-6)
    assert all(math.isnan(getattr(m, f"param{i}")) for i in range(2, 7))
    assert m.param7 == 0
    assert math.isclose(sent.angle_rad, 5 * DEG, rel_tol=1e-6)


@pytest.mark.parametrize("form", ["servo", "rc_override", "actuator"])
def test_non_finite_commands_are_refused(form: str) -> None:
    cap = Capture()
    out = make_output(cap, OutputConfig(form=form), (1, 1), 20 * DEG)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="non-finite"):
            out.command(bad)
    assert cap.msgs == []


def test_connection_strings_are_parsed_or_refused_clearly() -> None:
    assert parse_url("udpin:0.0.0.0:14550").kind == "udpin"
    assert parse_url("udp:127.0.0.1:14550").kind == "udpin"
    assert parse_url("udpout:127.0.0.1:14560").port == 14560
    assert parse_url("tcp:localhost:5760").kind == "tcp"
    ep = parse_url("/dev/ttyAMA0,921600")
    assert (ep.kind, ep.device, ep.baud) == ("serial", "/dev/ttyAMA0", 921600)
    assert parse_url("/dev/ttyACM0", baud=57600).baud == 57600
    for bad in ("udpout:127.0.0.1", "bogus:1:2", "udpin:host:99999"):
        with pytest.raises(ValueError, match="connection"):
            parse_url(bad)


def _frame(msg, sysid: int = 1, compid: int = 1) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, sysid, compid)))


def test_udp_link_decodes_counts_garbage_and_replies_to_the_sender(tmp_path) -> None:
    async def main() -> None:
        got: list = []
        link = Link("udpin:127.0.0.1:0", on_message=lambda m, t: got.append(m))
        # bind to an OS-chosen port: reach into the transport for the address
        await link.open()
        port = link._transport.get_extra_info("sockname")[1]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        att = mavlink.MAVLink_attitude_message(1000, 0.0, 0.1, 0.0, 0.0, 0.02, 0.0)
        loop = asyncio.get_running_loop()
        good = _frame(att)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        for data in (b"\x00garbage\xff" * 3, bytes(bad_crc), good + good):
            await loop.sock_sendto(sock, data, ("127.0.0.1", port))
        for _ in range(100):
            if len(got) >= 2:
                break
            await asyncio.sleep(0.01)
        assert [m.get_type() for m in got] == ["ATTITUDE", "ATTITUDE"]
        assert link.stats["bad_data"] >= 2
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
        data = await asyncio.wait_for(loop.sock_recv(sock, 1024), 2)
        hb = mavlink.MAVLink(None, 0, 0).parse_buffer(data)[0]
        assert hb.get_type() == "HEARTBEAT" and hb.get_srcComponent() == 191
        sock.close()
        link.close()

    asyncio.run(main())


def test_serial_link_reads_bytes_split_anywhere() -> None:
    master, slave = os.openpty()

    async def main() -> None:
        got: list = []
        link = Link(os.ttyname(slave), on_message=lambda m, t: got.append(m), baud=115200)
        await link.open()
        frame = _frame(mavlink.MAVLink_system_time_message(0, 1234))
        os.write(master, frame[:5])
        await asyncio.sleep(0.05)
        os.write(master, frame[5:] + frame)
        for _ in range(100):
            if len(got) >= 2:
                break
            await asyncio.sleep(0.01)
        assert [m.time_boot_ms for m in got] == [1234, 1234]
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
        await asyncio.sleep(0.05)
        out = mavlink.MAVLink(None, 0, 0).parse_buffer(os.read(master, 1024))
        assert out and out[0].get_type() == "HEARTBEAT"
        link.close()

    try:
        asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)


def test_tlog_is_readable_by_pymavlink(tmp_path) -> None:
    from pymavlink import mavutil

    path = tmp_path / "x.tlog"

    async def main() -> None:
        link = Link("udpout:127.0.0.1:9", on_message=lambda m, t: None, tlog_path=str(path))
        await link.open()
        link.feed(_frame(mavlink.MAVLink_system_time_message(0, 42)))
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
        link.close()

    asyncio.run(main())
    log = mavutil.mavlink_connection(str(path))
    kinds = []
    while (m := log.recv_match()) is not None:
        kinds.append(m.get_type())
    assert kinds == ["SYSTEM_TIME", "HEARTBEAT"]


def test_signing_signs_outgoing_and_rejects_unsigned_when_asked(tmp_path) -> None:
    from autopilot.signing import load_signing_key

    key_file = tmp_path / "key"
    key_file.write_text("ab" * 32)
    key = load_signing_key(str(key_file))
    got: list = []
    wire: list[bytes] = []
    link = Link("udpout:127.0.0.1:9", on_message=lambda m, t: got.append(m))
    link._write = wire.append  # type: ignore[method-assign]
    link.setup_signing(key, accept_unsigned=False)
    link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
    checker = mavlink.MAVLink(None, 0, 0)
    checker.signing.secret_key = key
    checker.signing.allow_unsigned_callback = lambda *_: False
    hb = checker.parse_buffer(wire[-1])[0]
    assert hb.get_type() == "HEARTBEAT" and hb.get_signed()
    # an unsigned frame is dropped and counted; a signed one is accepted
    link.feed(_frame(mavlink.MAVLink_system_time_message(0, 1)))
    assert got == [] and link.stats["bad_signature"] == 1
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key = key
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = link.parser.signing.timestamp + 1
    link.feed(bytes(mavlink.MAVLink_system_time_message(0, 2).pack(signer)))
    assert [m.time_boot_ms for m in got] == [2]


def test_tcp_link_streams_both_ways() -> None:
    async def main() -> None:
        frames: list[bytes] = []
        writers: list[asyncio.StreamWriter] = []

        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writers.append(writer)
            writer.write(_frame(mavlink.MAVLink_system_time_message(0, 77)))
            await writer.drain()
            frames.append(await reader.read(1024))

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        got: list = []
        link = Link(f"tcp:127.0.0.1:{port}", on_message=lambda m, t: got.append(m))
        await link.open()
        for _ in range(200):
            if got:
                break
            await asyncio.sleep(0.01)
        assert got and got[0].time_boot_ms == 77
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
        for _ in range(200):
            if frames:
                break
            await asyncio.sleep(0.01)
        hb = mavlink.MAVLink(None, 0, 0).parse_buffer(frames[0])[0]
        assert hb.get_type() == "HEARTBEAT"
        link.close()
        for w in writers:
            w.close()
        server.close()
        await server.wait_closed()

    asyncio.run(main())


def test_whole_frame_datagrams_decode_as_the_byte_parser_does() -> None:
    """The whole-frame path (every vehicle datagram) and parse_buffer agree: same
    messages, same counters, for clean, corrupted, MAVLink 1 and cut-short datagrams."""
    from autopilot import link as link_mod

    att = _frame(mavlink.MAVLink_attitude_message(1000, 0.0, 0.1, 0.0, 0.0, 0.02, 0.0))
    st = _frame(mavlink.MAVLink_system_time_message(0, 1000))
    bad = bytearray(att)
    bad[-1] ^= 0xFF
    v1 = mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3)
    v1_mav = mavlink.MAVLink(None, 1, 1)
    v1_mav.WIRE_PROTOCOL_VERSION = "1.0"
    datagrams = [
        att + st, bytes(bad) + st, b"\x00\x01" + st, st[:-3], att + st[:-1],
        bytes(v1.pack(v1_mav, force_mavlink1=True)) + st, att * 5,
    ]  # fmt: skip
    assert link_mod.whole_frames(att + st) == [(0, len(att)), (len(att), len(att) + len(st))]
    assert link_mod.whole_frames(b"\x00" + st) is None
    assert link_mod.whole_frames(st[:-1]) is None

    def run(fast: bool) -> tuple[list[tuple[str, int]], dict[str, int]]:
        got: list = []
        link = Link("udpout:127.0.0.1:9", on_message=lambda m, t: got.append(m))
        saved = link_mod.whole_frames
        if not fast:
            link_mod.whole_frames = lambda data: None  # type: ignore[assignment]
        try:
            for data in datagrams:
                link.feed_datagram(data)
        finally:
            link_mod.whole_frames = saved
        return [(m.get_type(), m.get_seq()) for m in got], dict(link.stats)

    fast_msgs, fast_stats = run(fast=True)
    slow_msgs, slow_stats = run(fast=False)
    assert fast_msgs == slow_msgs and fast_stats == slow_stats
    assert fast_stats["bad_data"] >= 2 and fast_stats["rx_truncated"] == 2


def test_udpin_reply_from_the_handler_goes_to_the_new_sender() -> None:
    """Messages are handed on inside the datagram callback: the sender must already be the
    reply peer when its first (trusted) message is handled."""

    async def main() -> None:
        link: Link

        def answer(msg, t_rx) -> None:
            link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))

        link = Link("udpin:127.0.0.1:0", on_message=answer)
        await link.open()
        port = link._transport.get_extra_info("sockname")[1]
        loop = asyncio.get_running_loop()
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for s in socks:
            s.setblocking(False)
            s.bind(("127.0.0.1", 0))
        for s in socks:  # first one sender, then another: each gets the answer to its own
            await loop.sock_sendto(s, _frame(mavlink.MAVLink_system_time_message(0, 1)),
                                   ("127.0.0.1", port))  # fmt: skip
            data = await asyncio.wait_for(loop.sock_recv(s, 1024), 2)
            assert mavlink.MAVLink(None, 0, 0).parse_buffer(data)[0].get_type() == "HEARTBEAT"
        assert link.stats["tx_no_peer"] == 0 and link.stats["peer_changed"] == 1
        for s in socks:
            s.close()
        link.close()

    asyncio.run(main())


def test_prepacked_do_set_servo_is_byte_for_byte_pymavlinks_frame() -> None:
    """The servo form packs its COMMAND_LONG itself (only the PWM changes): the frames
    must be exactly what pymavlink writes, sequence numbers and CRC included."""
    cfg = OutputConfig(servo=11, pwm=PwmMap(reversed=True))
    fast = Link("udpout:127.0.0.1:9", on_message=lambda m, t: None, source_component=191)
    slow = Link("udpout:127.0.0.1:9", on_message=lambda m, t: None, source_component=191)
    fast_wire: list[bytes] = []
    slow_wire: list[bytes] = []
    fast._write = fast_wire.append  # type: ignore[method-assign]
    slow._write = slow_wire.append  # type: ignore[method-assign]
    out = make_output(fast, cfg, (1, 1), 20 * DEG)
    angles = [0.0, 10 * DEG, -20 * DEG, 30 * DEG, 1e-4] * 60  # 300: the sequence wraps
    for a in angles:
        sent = out.command(a)
        slow.send(out._message(int(sent.raw)))  # pymavlink's own encoder, same fields
    assert fast_wire == slow_wire
    assert fast.mav.seq == slow.mav.seq == 300 % 256
    assert fast.mav.total_bytes_sent == slow.mav.total_bytes_sent
    m = mavlink.MAVLink(None, 0, 0).parse_buffer(fast_wire[1])[0]
    assert (m.command, m.param1, m.param2) == (mavlink.MAV_CMD_DO_SET_SERVO, 11, 1300)


def test_prepacked_do_set_servo_is_signed_when_signing_is_on(tmp_path) -> None:
    from autopilot.signing import load_signing_key

    key_file = tmp_path / "key"
    key_file.write_text("cd" * 32)
    link = Link("udpout:127.0.0.1:9", on_message=lambda m, t: None)
    wire: list[bytes] = []
    link._write = wire.append  # type: ignore[method-assign]
    link.setup_signing(load_signing_key(str(key_file)), accept_unsigned=False)
    make_output(link, OutputConfig(), (1, 1), 20 * DEG).command(10 * DEG)
    assert wire[-1][2] & mavlink.MAVLINK_IFLAG_SIGNED and len(wire[-1]) > 13 + 13
    reader = mavlink.MAVLink(None, 0, 0)
    reader.signing.secret_key = load_signing_key(str(key_file))
    reader.signing.allow_unsigned_callback = lambda *a: False
    m = reader.parse_buffer(wire[-1])[0]
    assert m.get_type() == "COMMAND_LONG" and m.param2 == 1700 and m.get_signed()
