"""The write side of the byte-stream links, with a peer that stops reading: a real pty
(autopilot/serial_port.py) and a real loopback TCP socket (autopilot/link.py). Nothing
buffers without bound, a buffer that does not drain within 1 s is reported, and a frame
that only waits is never reported as sent."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import tty

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import link as link_mod
from autopilot.link import Link
from autopilot.serial_port import STALL_S, TX_MAX, SerialPort

pytestmark = pytest.mark.timeout(60)


def _frame(mav: mavlink.MAVLink) -> bytes:
    msg = mavlink.MAVLink_command_long_message(1, 1, 183, 0, 9, 1500, 0, 0, 0, 0, 0)
    return msg.pack(mav)


def test_a_pty_nobody_reads_is_blocked_after_stall_s_bounded_and_unblocked_once_read() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    os.set_blocking(master, False)
    now = [0.0]
    loop = asyncio.new_event_loop()
    try:
        port = SerialPort(os.ttyname(slave), 921600, loop, on_data=lambda b: None,
                          clock=lambda: now[0])  # fmt: skip
        port.open()
        mav = mavlink.MAVLink(None, 1, 191)
        frame = _frame(mav)
        # the kernel takes what it can (~16 kB on Linux), then the port's own buffer
        written = 0
        while not port._tx:
            assert port.write(frame)
            written += len(frame)
            assert written < 1_000_000, "the pty never filled"
        assert port.blocked == ""  # waiting, not yet blocked
        now[0] = STALL_S * 0.9
        while port.write(frame):  # fills the port's buffer to its bound, no further
            pass
        assert len(port._tx) <= TX_MAX and port.stats["tx_overflow"] >= 1
        now[0] = STALL_S
        why = port.blocked
        assert why.startswith(f"serial: {os.ttyname(slave)} not draining") and "1.0s" in why
        assert not port.write(frame)  # refused: it would only wait
        assert port.stats["tx_stalled"] == 1 and port.stats["tx_refused_blocked"] >= 1
        # the other end reads again: the buffer drains, writes leave again
        drained = 0
        for _ in range(200):
            with contextlib.suppress(BlockingIOError):
                drained += len(os.read(master, 65536))
            loop.run_until_complete(asyncio.sleep(0.005))
            if not port._tx:
                break
        assert not port._tx and port.blocked == "" and drained > 0
        assert port.write(frame)
        port.close()
    finally:
        loop.close()
        os.close(master)
        os.close(slave)


def test_a_tcp_peer_that_stops_reading_is_refused_after_a_second_and_never_buffers_unbounded(
) -> None:  # fmt: skip
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]

    async def main() -> tuple[int, str, bool, int]:
        link = Link(f"tcp:127.0.0.1:{port}", on_message=lambda m, t: None)
        await link.open()
        peer, _ = server.accept()  # accepted, then never read
        try:
            assert link.unable() == ""
            chunk = b"\xfe" * 8192
            for _ in range(5000):  # fill the kernel's buffers on both sides
                link._write(chunk)
                if link._transport.get_write_buffer_size():
                    break
                await asyncio.sleep(0)
            queued = link._transport.get_write_buffer_size()
            assert queued > 0, "the socket never filled"
            for _ in range(20):
                link._write(chunk)
            bounded = link._transport.get_write_buffer_size()
            assert bounded <= link_mod.TX_MAX + len(chunk)
            await asyncio.sleep(link_mod.TX_STALL_S + 0.05)
            why = link.unable()
            left = link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            return bounded, why, left, link.stats["tx_refused_blocked"]
        finally:
            link.close()
            peer.close()

    try:
        bounded, why, left, refused = asyncio.run(main())
    finally:
        server.close()
    assert why.startswith("tcp: peer not reading") and bounded <= link_mod.TX_MAX + 8192
    assert left is False and refused >= 1
