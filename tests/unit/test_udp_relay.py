"""The tests' UDP relay (``tests/support/udp_relay.py``) on loopback: routing in tap and
broadcast mode, hooks that drop and rewrite, injection, counters, clean shutdown."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from tests.support.udp_relay import UdpRelay

pytestmark = pytest.mark.timeout(20)


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


@pytest.fixture
def upstream() -> Iterator[socket.socket]:
    s = _sock()
    yield s
    s.close()


def _recv(s: socket.socket) -> tuple[bytes, tuple[str, int]]:
    return s.recvfrom(65535)


def _silent(s: socket.socket, wait_s: float = 0.2) -> bool:
    s.settimeout(wait_s)
    try:
        s.recvfrom(65535)
    except TimeoutError:
        return True
    finally:
        s.settimeout(2.0)
    return False


def test_tap_forwards_both_ways_and_answers_only_the_latest_peer(upstream) -> None:
    with UdpRelay(upstream.getsockname()[1]) as relay:
        first, second = _sock(), _sock()
        first.sendto(b"one", ("127.0.0.1", relay.port))
        data, relay_addr = _recv(upstream)
        assert data == b"one"
        upstream.sendto(b"back", relay_addr)
        assert _recv(first)[0] == b"back"
        second.sendto(b"two", ("127.0.0.1", relay.port))  # a restarted client: new port
        assert _recv(upstream)[0] == b"two"
        upstream.sendto(b"again", relay_addr)
        assert _recv(second)[0] == b"again"
        assert _silent(first)  # the old peer no longer gets the upstream's traffic
        assert [d.data for d in relay.datagrams()] == [b"one", b"two"]
        assert relay.latest_peer == second.getsockname()
        assert list(relay.from_upstream) == [b"back", b"again"]
        assert relay.stats["peer_datagrams"] == 2 and relay.stats["upstream_datagrams"] == 2
        assert relay.stats["to_upstream"] == 2 and relay.stats["to_peers"] == 2
        first.close()
        second.close()


def test_broadcast_sends_each_peer_datagram_upstream_and_to_every_other_peer(upstream) -> None:
    with UdpRelay(upstream.getsockname()[1], broadcast=True) as relay:
        a, b = _sock(), _sock()
        a.sendto(b"hello-a", ("127.0.0.1", relay.port))
        _, relay_addr = _recv(upstream)
        b.sendto(b"hello-b", ("127.0.0.1", relay.port))
        assert _recv(upstream)[0] == b"hello-b"
        assert _recv(a)[0] == b"hello-b"  # a peer hears the other peers ...
        assert _silent(b)  # ... but never its own datagram back
        upstream.sendto(b"telemetry", relay_addr)
        assert _recv(a)[0] == b"telemetry" and _recv(b)[0] == b"telemetry"
        assert relay.peers == [a.getsockname(), b.getsockname()]
        a.close()
        b.close()


def test_hooks_drop_and_rewrite_and_inject_reaches_the_peer(upstream) -> None:
    def on_peer(dg):
        return None if dg.data.startswith(b"drop") else dg.data.upper()

    relay = UdpRelay(upstream.getsockname()[1], on_peer=on_peer, on_upstream=lambda d: d[::-1])
    try:
        peer = _sock()
        peer.sendto(b"drop me", ("127.0.0.1", relay.port))
        peer.sendto(b"keep", ("127.0.0.1", relay.port))
        data, relay_addr = _recv(upstream)
        assert data == b"KEEP"  # the dropped one never arrived
        upstream.sendto(b"abc", relay_addr)
        assert _recv(peer)[0] == b"cba"
        assert relay.inject(b"injected")
        data, src = _recv(peer)
        assert data == b"injected" and src == ("127.0.0.1", relay.port)
        assert [d.data for d in relay.datagrams()] == [b"drop me", b"keep"]  # kept as sent
        assert relay.stats["dropped_from_peers"] == 1 and relay.stats["injected"] == 1
        peer.close()
    finally:
        relay.close()


def test_inject_without_a_peer_fails_and_a_failing_hook_is_counted(upstream) -> None:
    def broken(_dg):
        raise ValueError("hook bug")

    with UdpRelay(upstream.getsockname()[1], on_peer=broken) as relay:
        assert not relay.inject(b"nobody to send to")
        peer = _sock()
        peer.sendto(b"x", ("127.0.0.1", relay.port))
        end = time.monotonic() + 2
        while not relay.errors and time.monotonic() < end:
            time.sleep(0.01)
        assert relay.stats["hook_errors"] == 1 and isinstance(relay.errors[0], ValueError)
        peer.sendto(b"y", ("127.0.0.1", relay.port))  # the relay thread is still alive
        while relay.stats["hook_errors"] < 2 and time.monotonic() < end:
            time.sleep(0.01)
        assert relay.stats["hook_errors"] == 2
        peer.close()


def test_messages_decodes_each_datagram_and_filters_by_kind_and_time(upstream) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    enc = mavlink.MAVLink(None, 1, 191)
    with UdpRelay(upstream.getsockname()[1]) as relay:
        peer = _sock()
        hb = enc.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4).pack(enc)
        text = enc.statustext_encode(6, b"hello").pack(enc)
        peer.sendto(hb + text, ("127.0.0.1", relay.port))  # two messages in one datagram
        _recv(upstream)
        t_mid = time.monotonic()
        peer.sendto(hb, ("127.0.0.1", relay.port))
        _recv(upstream)
        kinds = [m.get_type() for _, m in relay.messages()]
        assert kinds == ["HEARTBEAT", "STATUSTEXT", "HEARTBEAT"]
        assert len(relay.messages("HEARTBEAT")) == 2
        assert len(relay.messages("HEARTBEAT", t0_s=t_mid)) == 1
        assert relay.messages("STATUSTEXT")[0][1].text == "hello"
        peer.close()


def test_close_is_prompt_and_idempotent_and_frees_the_port(upstream) -> None:
    relay = UdpRelay(upstream.getsockname()[1])
    relay.close()
    relay.close()
    # the thread waits without a timeout: it ended because close() woke it
    assert not relay.thread.is_alive()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", relay.port))  # the port is free again
