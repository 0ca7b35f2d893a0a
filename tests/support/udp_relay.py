"""A loopback UDP relay for tests: the one helper that sits between MAVLink endpoints.

One :class:`UdpRelay` is a **router** (a ground station beside the service, as
mavlink-router sits on a vehicle computer), a **tap** (keep what the service sent, inject
datagrams it cannot tell from the vehicle's) and a **filter** (re-sign, drop or rewrite
what passes). *upstream* is the endpoint that listens; *peers* send to
:attr:`UdpRelay.port` first, each known by its first datagram's address. By default a
peer's datagram goes upstream and the upstream's to the latest peer; ``broadcast=True``
also sends to every other peer. Hooks (``on_peer``, ``on_upstream``; :func:`per_frame`
for one decoded message at a time) return the bytes to forward or ``None`` to drop;
:meth:`UdpRelay.inject_paced` injects at a fixed rate (storms "from the vehicle");
:attr:`UdpRelay.from_peers`, :attr:`UdpRelay.from_upstream` and :attr:`UdpRelay.stats`
keep what passed. One thread waits on a selector with a wake-up socket, so
:meth:`UdpRelay.close` returns at once; the sockets are non-blocking (an ICMP error can
make one readable with nothing to read). Loopback only.
"""

from __future__ import annotations

import collections
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from auv_lab.processes import free_udp_port, wait_for

HOST = "127.0.0.1"
Address = tuple[str, int]
#: A hook: (datagram) -> the bytes to forward, or None to drop it.
PeerHook = Callable[["Datagram"], bytes | None]
UpstreamHook = Callable[[bytes], bytes | None]

_MAX_DATAGRAM = 65535
_DRAIN = 256  # datagrams read from one socket per wake-up, so the other is not starved


class Datagram(NamedTuple):
    """A datagram received from a peer: monotonic arrival time, sender, bytes."""

    t_s: float
    addr: Address
    data: bytes


class Paced(NamedTuple):
    """What :meth:`UdpRelay.inject_paced` sent: datagrams, start and end (monotonic)."""

    sent: int
    t_start_s: float
    t_end_s: float


def frames(data: bytes) -> list[Any]:
    """The MAVLink messages of one datagram, decoded on their own (a fresh parser: UDP
    datagrams carry whole frames); what does not parse (BAD_DATA) is left out."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    parser = mavlink.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    return [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def per_frame(rewrite: Callable[[Any], bytes]) -> UpstreamHook:
    """A hook that calls ``rewrite`` with each decoded message of a datagram and forwards
    the bytes it returns, joined (``bytes(m.get_msgbuf())`` keeps a frame, ``b""`` drops
    it); a datagram left with nothing is dropped."""

    def hook(data: bytes) -> bytes | None:
        return b"".join(rewrite(m) for m in frames(data)) or None

    return hook


def rx_queue(port: int) -> tuple[int, int]:
    """(bytes queued, datagrams dropped) of the UDP socket bound to 127.0.0.1:``port``,
    from ``/proc/net/udp`` ((0, 0) when there is none)."""
    want = f"0100007F:{port:04X}"
    with open("/proc/net/udp", encoding="ascii") as f:
        for line in f.readlines()[1:]:
            parts = line.split()
            if parts[1] == want:
                return int(parts[4].split(":")[1], 16), int(parts[-1])
    return 0, 0


class UdpRelay:
    """A loopback UDP relay/tap between peers (who send to :attr:`port`) and one upstream.

    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        upstream_port: int,
        *,
        broadcast: bool = False,
        on_peer: PeerHook | None = None,
        on_upstream: UpstreamHook | None = None,
        keep_upstream: int = 64,
        send_buffer_bytes: int | None = None,
    ) -> None:
        self.port = free_udp_port()
        self.broadcast = broadcast
        self.on_peer = on_peer
        self.on_upstream = on_upstream
        self.peers: list[Address] = []  # in the order they first sent
        self.latest_peer: Address | None = None
        self.from_peers: list[Datagram] = []
        self.from_upstream: collections.deque[bytes] = collections.deque(maxlen=keep_upstream)
        self.stats: collections.Counter[str] = collections.Counter()
        self.errors: list[Exception] = []  # exceptions raised by the hooks
        self.local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.local.bind((HOST, self.port))
        if send_buffer_bytes is not None:
            self.local.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, send_buffer_bytes)
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.connect((HOST, upstream_port))
        self.local.setblocking(False)
        self.up.setblocking(False)
        self._wake_r, self._wake_w = socket.socketpair()
        self._selector = selectors.DefaultSelector()
        self._selector.register(self.local, selectors.EVENT_READ, self._from_peer)
        self._selector.register(self.up, selectors.EVENT_READ, self._from_upstream)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._stop = threading.Event()
        self._closed = False
        self.thread = threading.Thread(target=self._run, name=f"udp-relay-{self.port}", daemon=True)
        self.thread.start()

    # ------------------------------------------------------------------ thread
    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._selector.select():  # no timeout: close() wakes it
                if key.data is None:  # woken by close()
                    return
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                for _ in range(_DRAIN):
                    try:
                        data, addr = sock.recvfrom(_MAX_DATAGRAM)
                    except OSError:  # nothing left (BlockingIOError) or an ICMP error
                        break
                    try:
                        key.data(data, addr)
                    except Exception as exc:  # a hook's bug: keep relaying, keep the error
                        self.stats["hook_errors"] += 1
                        self.errors.append(exc)

    def _from_peer(self, data: bytes, addr: Address) -> None:
        dg = Datagram(time.monotonic(), addr, data)
        self.stats["peer_datagrams"] += 1
        if addr not in self.peers:
            self.peers.append(addr)
        self.latest_peer = addr
        self.from_peers.append(dg)
        out = data if self.on_peer is None else self.on_peer(dg)
        if out is None:
            self.stats["dropped_from_peers"] += 1
            return
        if self._send(self.up, out, None):
            self.stats["to_upstream"] += 1
        if self.broadcast:
            for peer in list(self.peers):
                if peer != addr and self._send(self.local, out, peer):
                    self.stats["to_peers"] += 1

    def _from_upstream(self, data: bytes, _addr: Address) -> None:
        self.stats["upstream_datagrams"] += 1
        self.from_upstream.append(data)
        out = data if self.on_upstream is None else self.on_upstream(data)
        if out is None:
            self.stats["dropped_from_upstream"] += 1
            return
        targets = list(self.peers) if self.broadcast else [self.latest_peer]
        for peer in targets:
            if peer is not None and self._send(self.local, out, peer):
                self.stats["to_peers"] += 1

    def _send(self, sock: socket.socket, data: bytes, addr: Address | None) -> bool:
        try:
            if addr is None:
                sock.send(data)
            else:
                sock.sendto(data, addr)
        except BlockingIOError:
            self.stats["send_buffer_full"] += 1
            return False
        except OSError:  # e.g. ECONNREFUSED from an earlier ICMP: nobody listens upstream
            self.stats["send_errors"] += 1
            return False
        return True

    # -------------------------------------------------------------- test side
    def inject(self, data: bytes, to: Address | None = None) -> bool:
        """Send ``data`` to a peer (default: the latest) from the relay's port, so it looks
        like upstream traffic. False when there is no peer yet or the send buffer is full
        (send the same datagram again)."""
        peer = to or self.latest_peer
        if peer is None:
            return False
        try:  # not through _send: the fuzz and flood tests call this in a tight loop
            self.local.sendto(data, peer)
        except OSError:  # BlockingIOError: the send buffer is full
            self.stats["inject_failed"] += 1
            return False
        self.stats["injected"] += 1
        return True

    def inject_paced(
        self,
        data: bytes,
        rate_hz: float,
        seconds: float,
        until: Callable[[], bool] | None = None,
        queue_max_bytes: int | None = None,
    ) -> Paced:
        """Inject ``data`` ``rate_hz`` times a second for ``seconds`` (or until ``until()``
        is true), to the latest peer; a refused send (no peer yet, buffer full) is not
        counted and the next one is due at the same pace. With ``queue_max_bytes``, no
        faster than the peer takes them: injecting waits while the peer's socket holds
        more (:func:`rx_queue`), so the kernel drops none of the genuine datagrams beside
        the storm, whatever the machine's load. Blocks the calling thread."""
        t_start = pace_t0 = time.monotonic()
        sent = paced = 0
        end = t_start + seconds
        while time.monotonic() < end and not (until is not None and until()):
            peer = self.latest_peer
            if queue_max_bytes is not None and peer is not None:
                held = False
                while rx_queue(peer[1])[0] > queue_max_bytes and time.monotonic() < end:
                    time.sleep(0.001)
                    held = True
                if held:  # the pace restarts from here: no catching up after a hold
                    pace_t0, paced = time.monotonic(), 0
            ok = self.inject(data)
            sent += ok
            paced += ok
            time.sleep(max(0.0, pace_t0 + paced / rate_hz - time.monotonic()))
        return Paced(sent, t_start, time.monotonic())

    def wait_datagrams(self, count: int, timeout_s: float) -> bool:
        """True once ``count`` datagrams came from the peers, False after ``timeout_s``."""
        return wait_for(lambda: len(self.from_peers) >= count, timeout_s, interval_s=0.05)

    def datagrams(self, peer: Address | None = None) -> list[Datagram]:
        """The datagrams received from ``peer`` (every peer when None), in arrival order."""
        got = list(self.from_peers)
        return got if peer is None else [d for d in got if d.addr == peer]

    def messages(
        self,
        kind: str | None = None,
        t0_s: float = -math.inf,
        t1_s: float = math.inf,
        peer: Address | None = None,
    ) -> list[tuple[float, Any]]:
        """(arrival time, message) of every MAVLink message the peers sent in
        ``[t0_s, t1_s)``, each datagram decoded on its own (:func:`frames`); ``kind``
        keeps one type."""
        out = []
        for dg in self.datagrams(peer):
            if not t0_s <= dg.t_s < t1_s:
                continue
            out += [(dg.t_s, m) for m in frames(dg.data) if kind is None or m.get_type() == kind]
        return out

    def statustexts(
        self, t0_s: float = -math.inf, t1_s: float = math.inf
    ) -> list[tuple[float, str]]:
        """(arrival time, text) of every STATUSTEXT the peers sent in ``[t0_s, t1_s)``."""
        return [(t, m.text) for t, m in self.messages("STATUSTEXT", t0_s, t1_s)]

    def close(self) -> None:
        """Stop the thread and close the sockets (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake_w.send(b"x")
        self.thread.join(timeout=5)
        self._selector.close()
        for s in (self.local, self.up, self._wake_r, self._wake_w):
            s.close()

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
