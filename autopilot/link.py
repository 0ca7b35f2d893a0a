"""The MAVLink link: a pymavlink connection string, decoded from the asyncio event loop.

pymavlink has no asyncio API, so the bytes are read by asyncio itself (a datagram
protocol for UDP, a stream protocol for TCP, ``loop.add_reader`` on the serial file
descriptor): nothing polls and nothing sleeps. A datagram of whole MAVLink 2 frames is
decoded frame by frame (the fast path of :mod:`auv_common.wire`, else pymavlink's decode);
anything else is fed to one ``MAVLink.parse_buffer()`` parser; each message goes to
``on_message(msg, t_rx_s)`` with its monotonic arrival time. Connection strings are
pymavlink's and MAVProxy's (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``,
``/dev/ttyX[,BAUD]``; :func:`auv_common.wire.parse_url`). Everything rejected is counted
in :attr:`Link.stats`, so floods and garbage stay visible without stalling the loop.
Signing is :mod:`autopilot.signing`, the ``.tlog`` :mod:`autopilot.tlog`; the receive
budget and the connection forms: docs/service.md "Architecture".
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from autopilot.signing import (
    TS_PER_S,
    TS_RESERVE_S,
    TS_SAVE_S,
    SigningClock,
    SigningParser,
    load_timestamp,
    signature_state,
    wall_timestamp,
)
from autopilot.tlog import TlogWriter
from auv_common.wire import (
    cut,
    decode_plain,
    decode_robust,
    frame_span,
    mavlink,
    pack_frame,
    parse_url,
    whole_frames,
)

MessageHandler = Callable[[Any, float], None]
# Receive work per event-loop turn: at most this many frames and bytes are
# parsed; the rest of the data is dropped before parsing and counted. A genuine vehicle
# datagram holds a handful of frames (ArduPilot and auv-sitl batch under ~1.4 kB); a
# 64 kB datagram of 5,000 tiny frames would take 70 ms of one callback unbounded.
RX_FRAMES_PER_TURN = 64
RX_BYTES_PER_TURN = 16384
# A byte stream (serial, TCP) is not cut: what is over this turn's budget waits for the next
# turns, up to this much; only beyond it are the oldest bytes dropped (counted).
RX_BACKLOG_MAX = 65536
# A byte stream's write side (TCP here; serial in autopilot/serial_port.py, the same
# figures): at most this many bytes wait for the kernel, and a buffer not emptied within
# TX_STALL_S means the peer stopped reading: writes are refused (not sent) until it drains.
TX_MAX = 16384
TX_STALL_S = 1.0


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
        self.parser = SigningParser(None, source_system, source_component)
        self.parser.robust_parsing = True
        self._signing: tuple[bytes, bool] | None = None
        self.signing_clock: SigningClock | None = None
        self._state_file: str | None = None
        self.stats: Counter[str] = Counter()
        self.tlog = TlogWriter(tlog_path) if tlog_path else None
        self._transport: Any = None
        self._peer: tuple[str, int] | None = None
        self._serial: Any = None  # autopilot.serial_port.SerialPort
        # False while a serial device is gone; on_transport(up) is told of each change.
        self.transport_up = True
        self.on_transport: Callable[[bool], None] | None = None
        self._server: asyncio.AbstractServer | None = None
        self._closed = False
        self._tx_since: float | None = None  # TCP: when the write buffer became non-empty
        self._loop: asyncio.AbstractEventLoop | None = None
        self._turn_left: list[int] | None = None  # [frames, bytes] left this loop turn
        self._backlog = bytearray()  # stream bytes over the budget, parsed on the next turns
        self._drain_scheduled = False
        self._sent_ok = False  # whether the last frame written left (see send())

    # ----------------------------------------------------------------- setup
    def _encoder(self, sysid: int, compid: int) -> mavlink.MAVLink:
        enc = mavlink.MAVLink(self._writer, sysid, compid)
        return enc

    def setup_signing(
        self, secret_key: bytes, accept_unsigned: bool, *, state_file: str | None = None
    ) -> None:
        """MAVLink 2 signing: sign everything we send, check what we receive.

        With ``accept_unsigned`` False, frames without a valid signature are dropped here
        (BAD_DATA, counted ``bad_signature``). With it True they are decoded and passed on
        with ``msg.get_signed()`` False, and the caller decides by source and kind (the
        service does: GCS requests must be signed, see docs/service.md "Security"); a frame
        with a signature that does not verify (wrong key, replayed or stale timestamp) still
        has the signed flag in its header (:func:`signature_state`). ``state_file`` keeps the
        outgoing timestamp across restarts (:class:`SigningClock`).
        """
        if len(secret_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(secret_key)}")

        def allow(_mav: Any, _msgid: int) -> bool:
            return accept_unsigned

        saved = load_timestamp(state_file) if state_file else None
        if saved is None and state_file:
            self.stats["signing_state_missing"] += 1
        self.signing_clock = SigningClock(max(wall_timestamp(), saved or 0))
        self._state_file = state_file
        # What we believe "now" is, for the one-minute check on a new incoming stream: the
        # wall clock, or the last persisted time on a computer without a real-time clock.
        receive_now = max(wall_timestamp(), (saved or 0) - int(TS_RESERVE_S * TS_PER_S))
        self.parser.signing.secret_key = secret_key
        self.parser.signing.sign_outgoing = False
        self.parser.signing.allow_unsigned_callback = allow
        self.parser.signing.timestamp = receive_now
        for mav in self._encoders.values():
            self._sign(mav, secret_key)
        self._signing = (secret_key, accept_unsigned)
        self.save_timestamp()

    def _sign(self, mav: mavlink.MAVLink, secret_key: bytes) -> None:
        mav.signing.secret_key = secret_key
        mav.signing.sign_outgoing = True
        mav.signing.allow_unsigned_callback = lambda *_: False
        mav.signing.link_id = 0
        mav.signing.timestamp = self.signing_clock.now()

    @property
    def signing(self) -> bool:
        """Whether MAVLink 2 signing is on."""
        return self._signing is not None

    def save_timestamp(self) -> None:
        """Persist "outgoing timestamp now + TS_RESERVE_S" (atomic replace; errors counted)."""
        if not self._state_file or self.signing_clock is None:
            return
        value = self.signing_clock.now() + int(TS_RESERVE_S * TS_PER_S)
        tmp = f"{self._state_file}.tmp"
        try:
            with open(tmp, "w", encoding="ascii") as f:
                f.write(f"{value}\n")
            os.replace(tmp, self._state_file)
        except OSError:
            self.stats["signing_state_error"] += 1

    def _save_timestamp_periodically(self) -> None:
        if self._closed or self._loop is None:
            return
        self.save_timestamp()
        self._loop.call_later(TS_SAVE_S, self._save_timestamp_periodically)

    async def open(self) -> None:
        """Open the transport (binds, connects or opens the serial port). An OSError says
        which part of the connection string is wrong: the host that does not resolve, the
        address that cannot be bound."""
        try:
            await self._open()
        except socket.gaierror as exc:
            raise OSError(
                f"connection {self.url!r}: unknown host {self.endpoint.host!r} ({exc.strerror})"
            ) from exc
        except OSError as exc:
            if self.endpoint.kind == "serial" or not exc.strerror:
                raise
            what = "listen on" if self.endpoint.kind in ("udpin", "tcpin") else "reach"
            raise OSError(
                f"connection {self.url!r}: cannot {what} "
                f"{self.endpoint.host}:{self.endpoint.port} ({exc.strerror})"
            ) from exc

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        self._loop = loop
        if self._state_file:
            loop.call_later(TS_SAVE_S, self._save_timestamp_periodically)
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
        """The serial device (autopilot/serial_port.py: reopened by its path if it goes)."""
        from autopilot.serial_port import SerialPort

        assert self._loop is not None
        self._serial = SerialPort(
            self.endpoint.device,
            self.endpoint.baud,
            self._loop,
            on_data=self.feed,
            on_state=self._on_transport_state,
            stats=self.stats,
        )
        self._serial.start()  # a device not there yet is waited for, as after an unplug

    def _on_transport_state(self, up: bool) -> None:
        """The serial device went away (False) or came back (True)."""
        self.transport_up = up
        if self.on_transport is not None:
            self.on_transport(up)

    def close(self) -> None:
        """Close the transport and the tlog (and persist the signing timestamp)."""
        self._closed = True
        self.save_timestamp()
        if self._serial is not None:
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
    def _new_turn(self) -> None:
        self._turn_left = None

    def _within_budget(self, data: bytes) -> bytes:
        """The part of ``data`` this event-loop turn may still parse. The budget is renewed
        on the next turn, so a burst of big inputs costs each turn a bounded slice and the
        tick runs between them."""
        left = self._turn_left
        if left is None:
            left = self._turn_left = [RX_FRAMES_PER_TURN, RX_BYTES_PER_TURN]
            if self._loop is not None:
                self._loop.call_soon(self._new_turn)
            else:  # fed outside a loop (tests): every call is its own turn
                self._turn_left = None
        size, frames = frame_span(data, left[0], left[1])
        left[0] -= frames
        left[1] -= size
        return data[:size]

    def feed(self, data: bytes) -> int:
        """A byte stream (serial, TCP): decode ``data`` and hand every good message to
        ``on_message`` (counts the rest). At most :data:`RX_FRAMES_PER_TURN` frames and
        :data:`RX_BYTES_PER_TURN` bytes are parsed per event-loop turn; the rest waits in a
        backlog parsed on the next turns (``rx_deferred_bytes``), and only beyond
        :data:`RX_BACKLOG_MAX` are the oldest bytes dropped (``rx_backlog_dropped_bytes``):
        a genuine burst after a pause is delayed, never lost. Returns how many messages
        were handed on that the peer could be trusted for."""
        self.stats["rx_bytes"] += len(data)
        self._backlog += data
        excess = len(self._backlog) - RX_BACKLOG_MAX
        if excess > 0:
            self.stats["rx_backlog_dropped_bytes"] += excess
            del self._backlog[:excess]
        return self._drain()

    def _drain(self) -> int:
        """Parse this turn's share of the stream backlog; the rest on the next turn."""
        self._drain_scheduled = False
        trusted = 0
        while self._backlog:
            now = self._within_budget(bytes(self._backlog))
            if not now:
                break
            del self._backlog[: len(now)]
            trusted += self._parse(now)
            if self._loop is not None:
                break  # one slice per turn; without a loop (tests) every slice is a turn
        if self._backlog and self._loop is not None and not self._drain_scheduled:
            self.stats["rx_deferred_bytes"] += len(self._backlog)
            self._drain_scheduled = True
            self._loop.call_soon(self._drain)
        return trusted

    def _parse(
        self,
        data: bytes,
        sender: tuple[str, int] | None = None,
        spans: list[tuple[int, int]] | None = None,
    ) -> int:
        """Decode ``data`` (within the budget) and hand on every good message.

        ``spans``: the frames of ``data`` when it is known to be whole MAVLink 2 frames
        (:func:`whole_frames`, computed here when not given and the parser holds nothing).
        ``sender`` (udpin: the datagram's source) becomes the peer replies go to as soon as
        one of its messages can be trusted, before that message is handed on, so an answer
        to it goes back to it."""
        t_rx = time.monotonic()
        if self.signing_clock is not None:
            sig = self.parser.signing
            sig.timestamp = max(sig.timestamp, self.signing_clock.now())
        try:
            # Whole frames (every vehicle datagram) are decoded one by one, as parse_buffer
            # would after its byte-wise framing (about a fifth of the parse, per tick).
            if spans is None and self.parser.buf_len() == 0:
                spans = whole_frames(data)
            if spans is None:
                msgs = self.parser.parse_buffer(data) or []
            elif self.parser.signing.secret_key is None:
                parser = self.parser
                msgs = [decode_plain(f) or decode_robust(parser, f) for f in cut(data, spans)]
            else:  # signing: pymavlink's decode checks the signature
                msgs = [decode_robust(self.parser, f) for f in cut(data, spans)]
        except Exception:
            self.stats["parse_error"] += 1
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            return 0
        stats, signed, tlog = self.stats, self._signing is not None, self.tlog
        deliver = self._on_message
        trusted = 0
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                key = "bad_signature" if "signature" in reason.lower() else "bad_data"
                stats[key] += 1
                continue
            if kind.startswith("UNKNOWN"):
                stats["unknown_msg"] += 1
                continue
            stats["rx_msgs"] += 1
            if signed:
                state = signature_state(msg)
                stats[f"rx_{state}"] += 1
                ok = state == "signed"
            else:
                ok = True
            if ok:
                trusted += 1
                if sender is not None and self._peer != sender:
                    if self._peer is not None:
                        stats["peer_changed"] += 1
                    self._peer = sender
            if tlog is not None:
                tlog.write(msg.get_msgbuf())
            deliver(msg, t_rx)
        return trusted

    def feed_datagram(self, data: bytes, sender: tuple[str, int] | None = None) -> Any:
        """One UDP datagram: whole frames only (MAVLink over UDP never splits a frame).

        At most :data:`RX_FRAMES_PER_TURN` frames / :data:`RX_BYTES_PER_TURN` bytes of it
        are parsed (cut at a frame boundary, found from the headers alone); the rest is
        dropped before parsing and counted (``rx_over_budget``, ``rx_budget_dropped_bytes``).
        The budget is the datagram's own: asyncio's datagram transport reads one datagram
        per readiness of its socket, so each event-loop turn feeds at most one (no timer
        renews a per-turn budget: that cost an extra event-loop pass per frame).
        A frame cut short at the end of a datagram is dropped and counted
        (``rx_truncated``) instead of staying in the parser, where it would swallow the
        start of the next datagram (a genuine ATTITUDE or the lockstep SYSTEM_TIME) as its
        missing bytes. An empty datagram is counted ``rx_empty``.
        """
        if not data:
            self.stats["rx_empty"] += 1
            return 0
        self.stats["rx_bytes"] += len(data)
        spans = whole_frames(data)
        if spans is None or len(spans) > RX_FRAMES_PER_TURN or len(data) > RX_BYTES_PER_TURN:
            size, _ = frame_span(data, RX_FRAMES_PER_TURN, RX_BYTES_PER_TURN)
            if size < len(data):  # a datagram is not a stream: the rest is dropped, counted
                self.stats["rx_over_budget"] += 1
                self.stats["rx_budget_dropped_bytes"] += len(data) - size
                data = data[:size]
                spans = whole_frames(data)
        result = self._parse(data, sender, spans) if data else 0
        parser = self.parser
        if parser.buf_len() > 0:
            self.stats["rx_truncated"] += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        return result

    # ----------------------------------------------------------------- send
    def send(self, msg: Any) -> bool:
        """Send ``msg`` as our own system/component; whether it left (see :meth:`unable`)."""
        if self.signing_clock is not None:
            self.mav.signing.timestamp = self.signing_clock.next()
        self._sent_ok = False
        self.mav.send(msg)
        return self._sent_ok

    def send_payload(self, msg_id: int, crc_extra: int, payload: bytes, build: Any) -> bool:
        """Send one unsigned MAVLink 2 frame from an already packed ``payload``.

        For the per-tick command: the frame pymavlink would write, with our ids and sequence
        (:func:`auv_common.wire.pack_frame`), without a message object and pymavlink's
        field-by-field pack.
        With signing set up, the message ``build()`` returns goes through :meth:`send`
        instead: signing keeps its one implementation. Whether it left, as :meth:`send`.
        """
        mav = self.mav
        if self._signing is not None or mav.signing.sign_outgoing:
            return self.send(build())
        buf = pack_frame(msg_id, crc_extra, payload, mav.seq, mav.srcSystem, mav.srcComponent)
        self._sent_ok = False
        self._write(buf)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return self._sent_ok

    def send_as(self, msg: Any, sysid: int, compid: int) -> bool:
        """Send ``msg`` with another source id (RC override must come from the GCS sysid)."""
        enc = self._encoders.get((sysid, compid))
        if enc is None:
            enc = self._encoder(sysid, compid)
            if self._signing is not None:
                self._sign(enc, self._signing[0])
            self._encoders[(sysid, compid)] = enc
        if self.signing_clock is not None:
            enc.signing.timestamp = self.signing_clock.next()
        self._sent_ok = False
        enc.send(msg)
        return self._sent_ok

    def unable(self) -> str:
        """Why nothing we send can leave now ("" when it can): no transport (TCP not
        connected, serial closed) or, on ``udpin``, no peer yet (replies go to the last
        sender we trust: any decoded frame, with signing only a validly signed one)."""
        if self._serial is None and self._transport is None:
            return f"{self.endpoint.kind}: not connected"
        if self._serial is not None and not self._serial.is_open:
            return f"serial: {self.endpoint.device} is gone (reopened when it returns)"
        if self.endpoint.kind == "udpin" and self._peer is None:
            trusted = "validly signed " if self._signing is not None else ""
            return f"udpin: no peer to send to (no {trusted}frame received yet)"
        if self._serial is not None:
            return self._serial.blocked
        return self._stream_blocked()

    def _stream_blocked(self) -> str:
        """TCP: why nothing we write leaves ("" when it does): asyncio's write buffer (what
        the kernel would not take) has not emptied for :data:`TX_STALL_S`."""
        t = self._transport
        if t is None or self.endpoint.kind not in ("tcp", "tcpin"):
            return ""
        queued = t.get_write_buffer_size()  # type: ignore[attr-defined]
        if not queued:
            self._tx_since = None
            return ""
        now = time.monotonic()
        if self._tx_since is None:
            self._tx_since = now
        waited = now - self._tx_since
        if waited < TX_STALL_S:
            return ""
        return f"{self.endpoint.kind}: peer not reading ({queued} bytes for {waited:.1f}s)"

    def _write(self, buf: bytes) -> None:
        try:
            if self._serial is not None:
                if not self._serial.write(buf):
                    return  # dropped (device gone or port full), counted by the port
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
            else:  # a byte stream (TCP): bounded, and refused while the peer does not read
                if self._stream_blocked():
                    self.stats["tx_refused_blocked"] += 1
                    return
                if self._transport.get_write_buffer_size() + len(buf) > TX_MAX:  # type: ignore[attr-defined]
                    self.stats["tx_overflow"] += 1
                    return
                self._transport.write(buf)
        except Exception:
            self.stats["tx_error"] += 1
            return
        self.stats["tx_msgs"] += 1
        self._sent_ok = True
        if self.tlog is not None:  # only what left: the tlog never shows a frame that did not
            self.tlog.write(buf)

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where replies go (udpin: the last sender)."""
        return self._peer


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: Link) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        # udpin replies go to the last sender, but only to one that sent a real (with
        # signing: a validly signed) message: garbage or a forged frame from anyone on the
        # network must not redirect the elevator commands.
        udpin = self.link.endpoint.kind == "udpin"
        self.link.feed_datagram(data, (addr[0], addr[1]) if udpin else None)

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
