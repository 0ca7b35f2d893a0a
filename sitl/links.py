"""UDP links of the SITL, addressed with pymavlink connection strings.

The SITL does its own datagram I/O (one plain non-blocking socket per link, multiplexed
with ``select``) instead of ``mavutil`` connections: each datagram is parsed on its own,
so a truncated one can never corrupt the next, and the lockstep loop has no per-message
overheads beyond the encoder. Forms: ``udpin:HOST:PORT`` (answer every peer that has sent
a valid message, up to ``max_peers``), ``udpout:HOST:PORT``, ``serial:pty`` (a
pseudo-terminal pair, :class:`PtyLink`, the service opening the other end as a serial
device) and ``tcpin:HOST:PORT`` (one TCP client at a time, :class:`TcpLink`, as ArduPilot's
SITL serves its SERIALn ports). The forms in use: docs/sitl-mavlink.md "Start it".
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import os
import socket
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_common import wire

Address = tuple[str, int]

# Large enough for any MAVLink 2 frame (280 bytes) and for several in one datagram.
_RECV_BYTES = 65535


class LinkUrlError(ValueError):
    """A connection string the SITL cannot open (the message says which and why)."""


class LinkInUseError(OSError):
    """A listen address that cannot be bound (already in use): exit status 1."""


@dataclass(frozen=True)
class LinkUrl:
    """A parsed connection string: ``mode`` is ``in`` (bind) or ``out`` (send to)."""

    mode: str
    host: str
    port: int
    text: str


def parse_url(text: str) -> LinkUrl:
    """Parse ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` / ``udpout:HOST:PORT`` /
    ``tcpin:HOST:PORT`` / ``serial:pty``: the connection strings of
    :func:`auv_common.wire.parse_url` the SITL opens, with an IPv4 host (``localhost`` is
    127.0.0.1) and a port in 1..65535."""
    scheme = text.strip().partition(":")[0]
    if scheme == "serial":
        if text.strip() != "serial:pty":
            raise LinkUrlError(f"{text!r}: the SITL serves serial only as serial:pty")
        return LinkUrl(mode="pty", host="", port=0, text=text)
    modes = {"udpin": "in", "udpout": "out", "tcpin": "tcp"}  # udp: is udpin
    try:
        ep = wire.parse_url(text)
    except ValueError as exc:
        raise LinkUrlError(str(exc)) from None
    if ep.kind not in modes:
        raise LinkUrlError(
            f"{text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT or serial:pty"
        )
    if not text.strip()[len(scheme) + 1 :].rpartition(":")[0]:  # no host: say which to bind
        raise LinkUrlError(f"{text!r}: expected {scheme}:HOST:PORT")
    host = ep.host
    if not 0 < ep.port < 65536:
        raise LinkUrlError(f"{text!r}: port {ep.port} is outside 1..65535")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        raise LinkUrlError(f"{text!r}: host {host!r} is not an IPv4 address") from None
    return LinkUrl(mode=modes[ep.kind], host=host, port=ep.port, text=text)


class _Batching:
    """Frames queued into one write of at most ``max_datagram_bytes`` (ArduPilot's UDP driver
    batches them too), sent by the link's own ``send``; shared by the UDP and pty links."""

    max_datagram_bytes: int
    _queue: list[bytes]
    _queued_bytes: int

    def send(self, data: bytes) -> None:  # pragma: no cover - each link defines it
        raise NotImplementedError

    def queue(self, frame: bytes) -> None:
        """Add one packed MAVLink frame to the next datagram (sent by :meth:`flush`)."""
        if self._queued_bytes + len(frame) > self.max_datagram_bytes and self._queue:
            self.flush()
        self._queue.append(frame)
        self._queued_bytes += len(frame)

    def flush(self) -> None:
        """Send the queued frames as one write (one datagram on UDP)."""
        if not self._queue:
            return
        data = self._queue[0] if len(self._queue) == 1 else b"".join(self._queue)
        self._queue.clear()
        self._queued_bytes = 0
        self.send(data)


class UdpLink(_Batching):
    """One non-blocking UDP socket and the peers it sends telemetry to."""

    stream = False  # datagrams: each one is parsed on its own

    def __init__(
        self, url: LinkUrl, max_peers: int, primary: bool, max_datagram_bytes: int = 1
    ) -> None:
        self.url = url
        self.primary = primary
        self.max_peers = max_peers
        # Queued frames are joined into datagrams of at most this size (1 = one per datagram).
        self.max_datagram_bytes = max_datagram_bytes
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peers: list[Address] = []
        self.send_errors = 0
        self.datagrams_sent = 0
        self._queue: list[bytes] = []
        self._queued_bytes = 0
        try:
            if url.mode == "in":
                # No SO_REUSEADDR: a second SITL on a port in use must fail, not share it.
                self.sock.bind((url.host, url.port))
            else:
                self.peers.append((url.host, url.port))
        except OSError as exc:
            self.sock.close()
            raise LinkInUseError(
                f"cannot listen on {url.host}:{url.port} ({url.text}): {exc.strerror}"
            ) from exc
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def learn(self, addr: Address) -> None:
        """Remember ``addr`` as a telemetry peer (udpin links only)."""
        if self.url.mode != "in" or addr in self.peers:
            return
        self.peers.append(addr)
        if len(self.peers) > self.max_peers:
            del self.peers[0]

    def send(self, data: bytes) -> None:
        """Send ``data`` to every peer; a full or refused socket loses it (counted), as UDP does."""
        if not self.peers:
            return
        self.datagrams_sent += 1
        sendto = self.sock.sendto
        for peer in self.peers:
            try:
                sendto(data, peer)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.ECONNREFUSED, errno.ENOBUFS):
                    raise
                self.send_errors += 1

    def recv(self) -> tuple[bytes, Address] | None:
        """One pending datagram, or None when there is none."""
        try:
            data, addr = self.sock.recvfrom(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:
            # ICMP port unreachable from an earlier send to a peer that went away.
            return None
        return data, addr

    def close(self) -> None:
        self.sock.close()


class PtyLink(_Batching):
    """The vehicle's end of a pseudo-terminal pair: the service's serial port is the other.

    The SITL keeps both ends open (the other one in raw mode: no echo, no line
    editing), so the device exists for as long as the SITL runs and a service may
    open, close and reopen it. Bytes are a stream: frames may be split across
    reads and are reassembled by the link's own parser (:attr:`parser`).
    ``symlink`` makes a stable name for the device (``/dev/ttyACM0`` stand-in).
    """

    stream = True
    max_peers = 1

    def __init__(
        self,
        url: LinkUrl,
        primary: bool,
        sysid: int,
        compid: int,
        symlink: str | None = None,
        max_datagram_bytes: int = 1,
    ) -> None:
        self.url = url
        self.primary = primary
        self.max_datagram_bytes = max_datagram_bytes
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.device = os.ttyname(self._slave)
        self.peers: list[Address] = [("pty", 0)]
        self.send_errors = 0
        self.datagrams_sent = 0
        self._queue: list[bytes] = []
        self._queued_bytes = 0
        self.parser: Any = mavlink.MAVLink(None, sysid, compid)
        self.parser.robust_parsing = True
        self.symlink: Path | None = None
        if symlink:
            path = Path(symlink)
            try:
                if path.is_symlink():
                    path.unlink()
                path.symlink_to(self.device)
            except OSError as exc:
                self.close()
                raise LinkUrlError(f"--pty-link {symlink}: {exc.strerror}") from exc
            self.symlink = path

    def fileno(self) -> int:
        return self.master

    def learn(self, _addr: Address) -> None:
        """A pty has one peer, the other end."""

    def send(self, data: bytes) -> None:
        """Write ``data``; what the pty cannot take (nobody reading) is lost, counted."""
        self.datagrams_sent += 1
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, OSError):
            n = 0
        if n < len(data):
            self.send_errors += 1

    def recv(self) -> tuple[bytes, Address] | None:
        """The bytes waiting on the pty, or None."""
        try:
            data = os.read(self.master, _RECV_BYTES)
        except (BlockingIOError, OSError):
            return None
        return (data, ("pty", 0)) if data else None

    def close(self) -> None:
        if self.symlink is not None:
            with contextlib.suppress(OSError):
                self.symlink.unlink()
            self.symlink = None
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class TcpLink(_Batching):
    """A TCP server for one client at a time (ArduPilot SITL's SERIALn over TCP).

    :meth:`fileno` is the listening socket until a client connects, then the client's
    (a client that goes away: listening again). Bytes are a stream, reassembled by the
    link's own parser, new for each client. What the client does not read waits in a
    bounded buffer (``max_buffered_bytes``); beyond it telemetry is lost, whole writes at
    a time (counted ``send_errors``), never a partial frame.
    """

    stream = True
    max_peers = 1
    max_buffered_bytes = 262_144

    def __init__(
        self, url: LinkUrl, primary: bool, sysid: int, compid: int, max_datagram_bytes: int = 1
    ) -> None:
        self.url = url
        self.primary = primary
        self.max_datagram_bytes = max_datagram_bytes
        self._ids = (sysid, compid)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((url.host, url.port))
            self.server.listen(1)
        except OSError as exc:
            self.server.close()
            raise LinkInUseError(
                f"cannot listen on {url.host}:{url.port} ({url.text}): {exc.strerror}"
            ) from exc
        self.server.setblocking(False)
        self.client: socket.socket | None = None
        self.peers: list[Address] = []
        self.clients = 0  # clients accepted
        self.send_errors = 0
        self.datagrams_sent = 0
        self._queue: list[bytes] = []
        self._queued_bytes = 0
        self._out = bytearray()  # written but not yet taken by the client's socket
        self.parser: Any = None

    def fileno(self) -> int:
        return (self.client or self.server).fileno()

    def learn(self, _addr: Address) -> None:
        """A TCP link has one peer, its client."""

    def _accept(self) -> None:
        try:
            sock, addr = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return
        if self.client is not None:
            self._drop()
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client, self.peers = sock, [addr]
        self.clients += 1
        self.parser = mavlink.MAVLink(None, *self._ids)
        self.parser.robust_parsing = True

    def _drop(self) -> None:
        if self.client is not None:
            with contextlib.suppress(OSError):
                self.client.close()
        self.client, self.peers = None, []
        self._out.clear()

    def send(self, data: bytes) -> None:
        """Write ``data`` to the client (none: dropped, as a serial port nobody reads)."""
        if self.client is None:
            return
        self.datagrams_sent += 1
        if len(self._out) + len(data) > self.max_buffered_bytes:
            self.send_errors += 1  # the client has not read for a while: lose this write
        else:
            self._out += data
        try:
            n = self.client.send(self._out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop()
            return
        del self._out[:n]

    def recv(self) -> tuple[bytes, Address] | None:
        """The bytes the client sent, or None (a new client accepted, nothing waiting)."""
        if self.client is None:
            self._accept()
            return None
        try:
            data = self.client.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            data = b""
        if not data:  # the client went away: listen for the next one
            self._drop()
            return None
        return data, self.peers[0]

    def close(self) -> None:
        self._drop()
        self.server.close()


# What the endpoint needs of a link.
Link = UdpLink | PtyLink | TcpLink
