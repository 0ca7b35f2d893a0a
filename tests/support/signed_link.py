"""The signed-link rig of the security tests (``tests/reliability/test_signed_*.py``,
``test_signing_keys.py``): MAVLink 2 signing against the real ``autopilot run`` process over
loopback UDP, with pymavlink ground stations that sign with the right key, with a wrong
key, and not at all.

Topology (as on a vehicle with mavlink-router): the service, the GCS clients and a signing
stand-in for the flight controller all talk through a UDP router (:class:`Hub`, the tests'
``UdpRelay``) that also keeps every datagram the service sent, so its signatures and
timestamps are checked by an independent parser.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from autopilot.link import mavlink
from autopilot.signing import SIGNING_EPOCH, TS_PER_S
from auv_lab.processes import Child
from tests.support.flight import Flight
from tests.support.inbox import Inbox
from tests.support.udp_relay import UdpRelay

PASSPHRASE = "correct-horse-battery-staple"
KEY = hashlib.sha256(PASSPHRASE.encode("ascii")).digest()  # MAVProxy's passphrase_to_key
WRONG_KEY = hashlib.sha256(b"not-the-passphrase").digest()
SVC = (1, 191)
MASK_Z = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE


class Resigner:
    """An ``on_upstream`` hook: re-signs the vehicle's frames with ``key`` (a flight
    controller with signing set up, as ArduSub after ``signing setup``)."""

    def __init__(self, key: bytes) -> None:
        self._parser = mavlink.MAVLink(None, 0, 0)
        self._parser.robust_parsing = True
        self._signer = mavlink.MAVLink(None, 1, 1)
        self._signer.signing.secret_key = key
        self._signer.signing.sign_outgoing = True
        self._signer.signing.timestamp = int((time.time() - SIGNING_EPOCH) * TS_PER_S)

    def __call__(self, data: bytes) -> bytes:
        out = bytearray()
        for m in self._parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self._signer.srcSystem = m.get_srcSystem()
            self._signer.srcComponent = m.get_srcComponent()
            self._signer.seq = m.get_seq()
            out += m.pack(self._signer)
        return bytes(out)


def _is_service(data: bytes) -> bool:
    # MAVLink 2 header: magic, len, incompat, compat, seq, sysid, compid
    return len(data) > 6 and data[0] == 0xFD and (data[5], data[6]) == SVC


class Hub(UdpRelay):
    """The router of these tests: a :class:`UdpRelay` in broadcast mode in front of the
    vehicle (listening on ``upstream_port``); the service and the GCSs are its peers.
    With ``resign_key`` the vehicle's frames are re-signed with it (:class:`Resigner`)."""

    def __init__(self, upstream_port: int, resign_key: bytes | None = None) -> None:
        hook = None if resign_key is None else Resigner(resign_key)
        super().__init__(upstream_port, broadcast=True, on_upstream=hook)

    @property
    def service_addr(self) -> tuple[str, int] | None:
        """The first peer whose frames come from 1/191 (the service)."""
        return next((d.addr for d in self.datagrams() if _is_service(d.data)), None)

    @property
    def from_service(self) -> list[bytes]:
        """Every datagram the service sent."""
        addr = self.service_addr
        return [] if addr is None else [d.data for d in self.datagrams(addr)]

    @property
    def from_others(self) -> list[tuple[tuple[str, int], bytes]]:
        """Every datagram the other peers (the GCSs) sent, with the sender (for replays)."""
        addr = self.service_addr
        return [(d.addr, d.data) for d in self.datagrams() if d.addr != addr]


class Gcs:
    """A pymavlink ground station on the hub, signing with ``key`` (None: unsigned)."""

    def __init__(
        self, hub: Hub, sysid: int = 255, key: bytes | None = None, timestamp: int | None = None
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{hub.port}", source_system=sysid, source_component=190
        )
        if key is not None:
            # link_id 0 for every GCS: the wrong-key one shares the genuine GCS's stream
            # (link, sysid, compid), which is what a forger on the same network would do.
            self.conn.setup_signing(key, sign_outgoing=True, initial_timestamp=timestamp, link_id=0)
        self.sent = 0
        self.inbox = Inbox(self.conn, accept=lambda m: m.get_srcComponent() == 191, keep=500)

    def hello(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def param_set(self, name: str, value: float) -> None:
        self.sent += 1
        self.conn.mav.param_set_send(*SVC, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)

    def param_read(self, name: str) -> None:
        self.conn.mav.param_request_read_send(*SVC, name.encode(), -1)

    def target_local(self, z: float) -> None:
        self.sent += 1
        self.conn.mav.set_position_target_local_ned_send(
            0, *SVC, mavlink.MAV_FRAME_LOCAL_NED, MASK_Z, 0, 0, z, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def target_global(self, depth: float) -> None:
        self.sent += 1
        self.conn.mav.set_position_target_global_int_send(
            0, *SVC, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MASK_Z,
            0, 0, -depth, 0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def command(self) -> None:
        self.sent += 1
        self.conn.mav.command_long_send(
            *SVC, mavlink.MAV_CMD_DO_SET_SERVO, 0, 9, 1900, 0, 0, 0, 0, 0
        )  # a "servo to full" request

    def recv(self, kind: str, cond: Any = None, timeout_s: float = 10.0) -> Any:
        """The next message of ``kind`` from the service (satisfying ``cond``); others are
        kept in arrival order for later calls."""
        return self.inbox.recv(
            lambda m: m.get_type() == kind and (cond is None or cond(m)), timeout_s
        )

    def drain(self, quiet_s: float = 0.3) -> None:
        """Forget what arrived so far (answers to earlier requests): read for ``quiet_s``
        (a non-blocking read stops at the first frame it refuses, e.g. an unsigned one)."""
        end = time.monotonic() + quiet_s
        while time.monotonic() < end:
            self.conn.recv_match(blocking=True, timeout=0.05)
        self.inbox.backlog.clear()

    def param(self, name: str) -> float:
        """The service's current value of ``name`` (PARAM_REQUEST_READ -> PARAM_VALUE)."""
        self.drain()  # no stale PARAM_VALUE (e.g. answers to someone else's refused set)
        for _ in range(3):
            self.param_read(name)
            m = self.recv("PARAM_VALUE", lambda m: m.param_id == name, timeout_s=3)
            if m is not None:
                return float(m.param_value)
        raise AssertionError(f"no PARAM_VALUE {name}")

    def close(self) -> None:
        self.conn.close()


def key_file(tmp: Path, content: bytes, mode: int = 0o600, name: str = "signing.key") -> Path:
    path = tmp / name
    path.write_bytes(content)
    path.chmod(mode)
    return path


def service(
    started: list[Child], tmp: Path, port: int, config: dict, name: str = "autopilot"
) -> Child:
    """``autopilot run`` (wall clock) with ``udpout`` to ``port``, recording to NAME.jsonl."""
    flight = Flight(tmp, started, sitl_port=port)
    return flight.service(config, clock="wall", name=name, record=tmp / f"{name}.jsonl")


def sitl(started: list[Child], tmp: Path, port: int, duration_s: float = 120.0) -> Child:
    """A real-time auv-sitl on ``port`` holding 5 m without noise for ``duration_s``."""
    scen = tmp / "free.yaml"
    scen.write_text(
        f"name: free\nduration_s: {duration_s}\nnoise: false\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n"
    )
    return Flight(tmp, started, sitl_port=port).sitl(scen, lockstep=False)


def replayable(data: bytes, name: str, value: float) -> bool:
    """Whether ``data`` is a validly signed PARAM_SET ``name`` = ``value`` (with KEY)."""
    p = mavlink.MAVLink(None, 0, 0)
    p.robust_parsing = True
    p.signing.secret_key = KEY
    p.signing.allow_unsigned_callback = lambda *_: False
    for m in p.parse_buffer(data) or []:
        if m.get_type() == "PARAM_SET" and m.param_id == name:
            return abs(m.param_value - value) < 1e-6
    return False


def check_service_frames(frames: list[bytes], key: bytes) -> dict[str, int]:
    """Every frame the service sent: verified with ``key`` by a parser that refuses unsigned
    ones; timestamps (from the signature block) strictly increasing and near the wall clock."""
    strict = mavlink.MAVLink(None, 0, 0)
    strict.robust_parsing = True
    strict.signing.secret_key = key
    strict.signing.allow_unsigned_callback = lambda *_: False
    strict.signing.timestamp = int((time.time() - SIGNING_EPOCH - 3600) * TS_PER_S)
    good = bad = back = 0
    last = -1
    worst_skew_s = 0.0
    now = time.time()
    for data in frames:
        for m in strict.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                bad += 1
                continue
            good += 1
            buf = m.get_msgbuf()
            lo, hi = struct.unpack("<IH", bytes(buf[-12:-6]))
            ts = lo + (hi << 32)
            back += ts <= last
            last = max(last, ts)
            worst_skew_s = max(worst_skew_s, abs(SIGNING_EPOCH + ts / TS_PER_S - now))
    return {"verified": good, "bad": bad, "backwards": back, "skew_s": int(worst_skew_s)}


# --------------------------------------------------------------------------------- tests
