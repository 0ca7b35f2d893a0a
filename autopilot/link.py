"""The MAVLink link: a pymavlink connection string, decoded from the asyncio event loop.

pymavlink has no asyncio API, so the bytes are read by asyncio itself (a datagram
protocol for UDP, a stream protocol for TCP, ``loop.add_reader`` on the serial
file descriptor) and fed to one ``MAVLink.parse_buffer()`` parser: nothing polls
and nothing sleeps. Each decoded message is handed to ``on_message(msg, t_rx_s)``
with its monotonic arrival time. MAVLink 2, ``ardupilotmega`` dialect.

Connection strings (as pymavlink and MAVProxy spell them):

- ``udpin:HOST:PORT`` (or ``udp:``): listen; replies go to the last sender;
- ``udpout:HOST:PORT``: send to HOST:PORT (the vehicle or a router listening there);
- ``tcp:HOST:PORT``: connect (reconnects after a loss), ``tcpin:HOST:PORT``: listen;
- ``/dev/ttyXXX`` or ``/dev/ttyXXX,BAUD``: a serial port (baud from config otherwise).

Everything that is rejected is counted in :attr:`Link.stats` (bad CRC/prefix,
bad signature, unknown ids, send failures) so floods and garbage stay visible
without ever stalling the loop. Optional MAVLink 2 signing uses pymavlink's own
implementation (:meth:`Link.setup_signing`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MessageHandler = Callable[[Any, float], None]
SERIAL_TX_MAX = 16384  # bytes queued for a slow serial port before frames are dropped


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: str  # udpin | udpout | tcp | tcpin | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


def parse_url(url: str, baud: int = 115200) -> Endpoint:
    """Parse a pymavlink-style connection string; a ValueError says what was wrong."""
    text = url.strip()
    for prefix, kind in (
        ("udpin:", "udpin"),
        ("udp:", "udpin"),
        ("udpout:", "udpout"),
        ("tcpin:", "tcpin"),
        ("tcp:", "tcp"),
    ):
        if text.startswith(prefix):
            host, sep, port_text = text[len(prefix) :].rpartition(":")
            lowest = 0 if kind in ("udpin", "tcpin") else 1  # 0: the OS picks a port
            if not sep or not port_text.isdigit() or not lowest <= int(port_text) < 65536:
                raise ValueError(f"connection {url!r}: expected {prefix}HOST:PORT")
            return Endpoint(kind, host=host or "0.0.0.0", port=int(port_text))
    if text.startswith("serial:"):
        text = text[len("serial:") :]
    if text.startswith("/") or text.upper().startswith("COM"):
        device, sep, baud_text = text.partition(",")
        if sep:
            if not baud_text.isdigit():
                raise ValueError(f"connection {url!r}: baud {baud_text!r} is not a number")
            baud = int(baud_text)
        return Endpoint("serial", device=device, baud=baud)
    raise ValueError(
        f"connection {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT or a serial device path"
    )


class TlogWriter:
    """A ``.tlog`` (what MAVProxy writes and ``mavlogdump.py`` reads): per message, an 8-byte
    big-endian microsecond UNIX timestamp followed by the raw MAVLink frame."""

    def __init__(self, path: str) -> None:
        self._file = open(path, "ab")  # noqa: SIM115 - closed in close()
        self._last_flush = time.monotonic()
        self.errors = 0

    def write(self, frame: bytes) -> None:
        try:
            self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))
        except (OSError, ValueError):  # disk full / closed: the link must go on
            self.errors += 1

    def maybe_flush(self, every_s: float = 1.0) -> None:
        now = time.monotonic()
        if now - self._last_flush >= every_s:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._file.flush()
            self._file.close()


class _Writer:
    """File-like sink pymavlink's encoder writes packed frames into."""

    def __init__(self, link: Link) -> None:
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link._write(buf)


class Link:
    """One MAVLink connection, owned by the event loop that opened it."""

    def __init__(
        self,
        url: str,
        *,
        on_message: MessageHandler,
        source_system: int = 1,
        source_component: int = 191,
        baud: int = 115200,
        tlog_path: str | None = None,
    ) -> None:
        self.endpoint = parse_url(url, baud)
        self.url = url
        self._on_message = on_message
        self._writer = _Writer(self)
        self.mav = self._encoder(source_system, source_component)
        self._encoders: dict[tuple[int, int], mavlink.MAVLink] = {
            (source_system, source_component): self.mav
        }
        self.parser = mavlink.MAVLink(None, source_system, source_component)
        self.parser.robust_parsing = True
        self.stats: Counter[str] = Counter()
        self.tlog = TlogWriter(tlog_path) if tlog_path else None
        self._transport: Any = None
        self._peer: tuple[str, int] | None = None
        self._serial: Any = None
        self._serial_tx = bytearray()  # bytes the serial port could not take yet
        self._server: asyncio.AbstractServer | None = None
        self._closed = False
        self._loop: asyncio.AbstractEventLoop | None = None

    # ----------------------------------------------------------------- setup
    def _encoder(self, sysid: int, compid: int) -> mavlink.MAVLink:
        enc = mavlink.MAVLink(self._writer, sysid, compid)
        return enc

    def setup_signing(self, secret_key: bytes, accept_unsigned: bool) -> None:
        """MAVLink 2 signing: sign everything we send, check what we receive.

        Rejected (bad or missing signature) frames become BAD_DATA and are counted.
        """
        if len(secret_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(secret_key)}")

        def allow(_mav: Any, _msgid: int) -> bool:
            return accept_unsigned

        initial = int((time.time() - 1420070400) * 100 * 1000)  # 10 us since 2015-01-01
        for mav in (self.parser, *self._encoders.values()):
            mav.signing.secret_key = secret_key
            mav.signing.sign_outgoing = True
            mav.signing.allow_unsigned_callback = allow
            mav.signing.timestamp = initial
            mav.signing.link_id = 0
        self._signing = (secret_key, accept_unsigned)

    async def open(self) -> None:
        """Open the transport (binds, connects or opens the serial port)."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        ep = self.endpoint
        if ep.kind == "udpin":
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), local_addr=(ep.host, ep.port)
            )
        elif ep.kind == "udpout":
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), remote_addr=(ep.host, ep.port)
            )
            self._peer = (ep.host, ep.port)
        elif ep.kind == "tcp":
            await self._tcp_connect()
        elif ep.kind == "tcpin":
            self._server = await loop.create_server(
                lambda: _StreamProtocol(self), host=ep.host, port=ep.port
            )
        elif ep.kind == "serial":
            self._open_serial()
        else:  # pragma: no cover - parse_url only yields the kinds above
            raise ValueError(ep.kind)

    async def _tcp_connect(self) -> None:
        assert self._loop is not None
        ep = self.endpoint
        try:
            await self._loop.create_connection(lambda: _StreamProtocol(self), ep.host, ep.port)
        except OSError:
            self.stats["connect_failed"] += 1
            self._schedule_reconnect()

    def _schedule_reconnect(self) -> None:
        if self._closed or self._loop is None or self.endpoint.kind != "tcp":
            return
        self._loop.call_later(1.0, lambda: asyncio.ensure_future(self._tcp_connect()))

    def _open_serial(self) -> None:
        import serial  # pyserial: a pymavlink dependency

        assert self._loop is not None
        self._serial = serial.Serial(self.endpoint.device, self.endpoint.baud, timeout=0)
        self._loop.add_reader(self._serial.fileno(), self._serial_readable)

    def _serial_write(self, buf: bytes) -> None:
        """Non-blocking serial write: what the port cannot take now waits in a bounded buffer
        flushed by ``loop.add_writer``, so a slow link never blocks the tick."""
        if self._serial_tx:
            if len(self._serial_tx) + len(buf) > SERIAL_TX_MAX:
                self.stats["tx_overflow"] += 1
                return
            self._serial_tx += buf
            return
        try:
            n = os.write(self._serial.fileno(), buf)
        except BlockingIOError:
            n = 0
        if n < len(buf):
            self._serial_tx += buf[n:]
            assert self._loop is not None
            self._loop.add_writer(self._serial.fileno(), self._serial_flush)

    def _serial_flush(self) -> None:
        try:
            n = os.write(self._serial.fileno(), self._serial_tx)
        except BlockingIOError:
            return
        except OSError:
            self.stats["tx_error"] += 1
            n = len(self._serial_tx)
        del self._serial_tx[:n]
        if not self._serial_tx and self._loop is not None:
            self._loop.remove_writer(self._serial.fileno())

    def _serial_readable(self) -> None:
        try:
            data = self._serial.read(self._serial.in_waiting or 1)
        except Exception:
            self.stats["serial_read_error"] += 1
            return
        if data:
            self.feed(data)

    def close(self) -> None:
        """Close the transport and the tlog."""
        self._closed = True
        if self._serial is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(self._serial.fileno())
                    self._loop.remove_writer(self._serial.fileno())
            self._serial.close()
            self._serial = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._server is not None:
            self._server.close()
            self._server = None
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None

    # -------------------------------------------------------------- receive
    def feed(self, data: bytes) -> None:
        """Decode ``data`` and hand every good message to ``on_message`` (counts the rest)."""
        t_rx = time.monotonic()
        self.stats["rx_bytes"] += len(data)
        try:
            msgs = self.parser.parse_buffer(data)
        except Exception:
            self.stats["parse_error"] += 1
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            return
        if not msgs:
            return
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                key = "bad_signature" if "signature" in reason.lower() else "bad_data"
                self.stats[key] += 1
                continue
            if kind.startswith("UNKNOWN"):
                self.stats["unknown_msg"] += 1
                continue
            self.stats["rx_msgs"] += 1
            if self.tlog is not None:
                self.tlog.write(msg.get_msgbuf())
            self._on_message(msg, t_rx)

    def feed_datagram(self, data: bytes) -> Any:
        """One UDP datagram: whole frames only (MAVLink over UDP never splits a frame).

        A frame cut short at the end of a datagram is dropped and counted
        (``rx_truncated``) instead of staying in the parser, where it would swallow the
        start of the next datagram (a genuine ATTITUDE or the lockstep SYSTEM_TIME) as its
        missing bytes. An empty datagram is counted ``rx_empty``.
        """
        if not data:
            self.stats["rx_empty"] += 1
            return 0
        result = self.feed(data)
        parser = self.parser
        if parser.buf_len() > 0:
            self.stats["rx_truncated"] += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        return result

    # ----------------------------------------------------------------- send
    def send(self, msg: Any) -> None:
        """Send ``msg`` as our own system/component."""
        self.mav.send(msg)

    def send_as(self, msg: Any, sysid: int, compid: int) -> None:
        """Send ``msg`` with another source id (RC override must come from the GCS sysid)."""
        enc = self._encoders.get((sysid, compid))
        if enc is None:
            enc = self._encoder(sysid, compid)
            signing = getattr(self, "_signing", None)
            if signing is not None:
                enc.signing.secret_key = signing[0]
                enc.signing.sign_outgoing = True
                enc.signing.timestamp = self.mav.signing.timestamp
            self._encoders[(sysid, compid)] = enc
        enc.send(msg)

    def _write(self, buf: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(buf)
        try:
            if self._serial is not None:
                self._serial_write(buf)
            elif self._transport is None:
                self.stats["tx_no_transport"] += 1
                return
            elif self.endpoint.kind in ("udpin", "udpout"):
                if self._peer is None:
                    self.stats["tx_no_peer"] += 1
                    return
                if self.endpoint.kind == "udpout":
                    self._transport.sendto(buf)
                else:
                    self._transport.sendto(buf, self._peer)
            else:
                self._transport.write(buf)
        except Exception:
            self.stats["tx_error"] += 1
            return
        self.stats["tx_msgs"] += 1

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where replies go (udpin: the last sender)."""
        return self._peer


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: Link) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.link.endpoint.kind == "udpin":
            self.link._peer = (addr[0], addr[1])
        self.link.feed_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on a connected socket: the peer is not up (yet).
        self.link.stats["udp_error"] += 1


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, link: Link) -> None:
        self.link = link

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        if self.link._transport is not None and self.link.endpoint.kind == "tcpin":
            self.link._transport.close()  # the newest client wins
        self.link._transport = transport
        self.link.stats["connections"] += 1

    def data_received(self, data: bytes) -> None:
        self.link.feed(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.link.stats["disconnects"] += 1
        self.link._transport = None
        self.link._schedule_reconnect()


def load_signing_key(path: str) -> bytes:
    """A 32-byte signing key from ``path``: raw 32 bytes or 64 hex characters."""
    raw = open(path, "rb").read()  # noqa: SIM115
    text = raw.strip()
    if len(text) == 64:
        with contextlib.suppress(ValueError):
            return bytes.fromhex(text.decode("ascii"))
    if len(raw) == 32:
        return raw
    raise ValueError(f"{path}: signing key must be 32 raw bytes or 64 hex characters")
