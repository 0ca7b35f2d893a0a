"""Security: MAVLink 2 signing, the allow-list and range checks, tested
against the real ``autopilot run`` process over loopback UDP with pymavlink ground stations
that sign with the right key, with a wrong key, and not at all.

Topology (as on a vehicle with mavlink-router): the service, the GCS clients and a signing
stand-in for the flight controller all talk through a UDP router (:class:`Hub`, the tests'
``UdpRelay``) that also keeps every datagram the service sent, so its signatures and
timestamps are checked by an independent parser.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import socket
import stat
import struct
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from autopilot.link import mavlink
from autopilot.signing import SIGNING_EPOCH, TS_PER_S, parse_signing_key
from auv_common import record
from auv_lab.processes import Child, children, console_script, free_udp_port, start
from tests.support.flight import Flight, commands_out_of_limits, service_argv, service_counters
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
@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_signed_requests_obeyed_unsigned_wrong_key_and_foreign_sysid_refused(
    tmp_path: Path, reliability
) -> None:
    kf = key_file(tmp_path, (PASSPHRASE + "\n").encode())  # MAVProxy-style passphrase file
    n = 25  # of each kind, from each attacker
    with children(tmp_path / "logs") as started:
        sitl_port = free_udp_port()
        hub = Hub(sitl_port, resign_key=KEY)  # the flight controller signs too
        good = Gcs(hub, 255, KEY)
        unsigned = Gcs(hub, 255, None)
        future = int((time.time() - SIGNING_EPOCH + 86400) * TS_PER_S)  # a day ahead
        wrong = Gcs(hub, 255, WRONG_KEY, timestamp=future)
        foreign = Gcs(hub, 42, KEY)  # right key, not on the allow-list
        try:
            for g in (good, unsigned, wrong, foreign):
                g.hello()
            svc = service(
                started, tmp_path, hub.port,
                {"target_depth_m": 5.0, "link": {"signing_key_file": str(kf),
                 "allowed_sysids": [255]}},
            )  # fmt: skip
            sitl(started, tmp_path, sitl_port)
            assert good.recv("HEARTBEAT"), svc.output()[-3000:]
            assert good.param("PID_DEPTH_KP") != 0.77
            # the genuine GCS establishes its stream, then the forgers go at it
            good.param_set("PID_DEPTH_KP", 0.11)
            assert good.recv("PARAM_VALUE", lambda m: abs(m.param_value - 0.11) < 1e-6)
            forged_targets: set[float] = set()
            for i in range(n):
                for k, g in enumerate((unsigned, wrong, foreign)):
                    depth = 30.0 + i + 0.1 * k
                    forged_targets.add(depth)
                    g.param_set("PID_DEPTH_KP", 0.77)
                    g.param_set("AP_TARGET_M", depth)
                    g.target_local(depth)
                    g.target_global(depth)
                    g.command()
                time.sleep(0.005)
            time.sleep(0.5)
            # nothing forged took effect ...
            assert good.param("PID_DEPTH_KP") == pytest.approx(0.11)
            assert good.param("AP_TARGET_M") == pytest.approx(5.0)
            # ... and the genuine GCS is still obeyed on the same stream the wrong key forged
            # far-future timestamps on (pymavlink alone would now take it for a replay)
            good.drain()
            obeyed = 0

            def echoed(z: float) -> bool:
                m = good.recv("POSITION_TARGET_LOCAL_NED", lambda m: abs(m.z - z) < 1e-4)
                return m is not None

            for depth in (6.0, 7.0):
                good.target_local(depth)
                obeyed += echoed(depth)
            good.param_set("PID_DEPTH_KP", 0.12)
            pv = good.recv("PARAM_VALUE", lambda m: abs(m.param_value - 0.12) < 1e-6)
            obeyed += pv is not None
            good.target_global(8.0)
            obeyed += echoed(8.0)
            good.command()
            ack = good.recv("COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_DO_SET_SERVO)
            obeyed += ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
            # a replay: the genuine, validly signed "PID_DEPTH_KP 0.11" frame captured on the
            # network and sent again (its timestamp is old for its stream: refused)
            captured = [d for _, d in hub.from_others if replayable(d, "PID_DEPTH_KP", 0.11)]
            assert captured, "the genuine PARAM_SET was not captured"
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
                for _ in range(3):
                    raw.sendto(captured[0], ("127.0.0.1", hub.port))
            time.sleep(0.3)
            replay_held = good.param("PID_DEPTH_KP") == pytest.approx(0.12)
            time.sleep(2.0)  # control on the re-signed telemetry, towards the new target
        finally:
            for g in (good, unsigned, wrong, foreign):
                g.close()
            hub.close()
        for child in reversed(started):
            child.stop()
    c = service_counters(svc)
    gcs, link = c["gcs"], c["link"]
    assert obeyed == 5, svc.output()[-3000:]
    assert replay_held
    # each forged request refused and counted by kind: unsigned, wrong key, foreign sysid
    for state in ("unsigned", "badsig"):
        replays = 3 if state == "badsig" else 0
        assert gcs.get(f"refused_{state}_param_set") == 2 * n + replays, gcs
        assert gcs.get(f"refused_{state}_target") == 2 * n, gcs
        assert gcs.get(f"refused_{state}_command") == n, gcs
    assert gcs.get("rejected_sysid") == 5 * n, gcs  # signed, but sysid 42 is not allowed
    assert link.get("rx_badsig", 0) >= 5 * n
    # the record: no forged target ever in force, every elevator command within limits
    rec = record.read(tmp_path / "autopilot.jsonl")
    in_force = {r["target_depth_m"] for r in rec}
    assert not in_force & forged_targets and {5.0, 8.0} <= in_force
    out_of_limits = commands_out_of_limits(rec)
    assert out_of_limits == 0
    controlled = sum(r["mode"] == "control" for r in rec)
    assert controlled >= 40  # the re-signed telemetry was used: it controlled
    # everything the service sent was signed with the key, timestamps never went back
    frames = check_service_frames(hub.from_service, KEY)
    assert frames["verified"] > 50 and frames["bad"] == 0 and frames["backwards"] == 0, frames
    assert frames["skew_s"] <= 5, frames
    forged = 3 * 5 * n + 3  # + 3 replays of a genuine frame
    refused = sum(v for k, v in gcs.items() if k.startswith("refused_")) + gcs["rejected_sysid"]
    reliability.add(
        "security: forged GCS requests",
        inputs_tried=forged + 5,
        faults_injected=forged,
        survived=refused == forged and obeyed == 5,
        commands_out_of_limits=out_of_limits,
        records_lost=0,
        note=f"{refused}/{forged} unsigned, wrong-key, foreign-sysid, replayed refused; 5/5 signed "
        f"obeyed; {frames['verified']} sent frames verified, 0 unsigned",
    )


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_out_of_range_values_and_targets_refused_with_the_bound_reported(
    tmp_path: Path, reliability
) -> None:
    kf = key_file(tmp_path, KEY.hex().encode() + b"\n")  # the hex form of the same key
    bad_params = [
        ("PID_DEPTH_KP", 99.0, "maximum 10"),
        ("PID_DEPTH_KP", -1.0, "minimum 0"),
        ("AP_TARGET_M", 900.0, "maximum 50"),
        ("AP_TARGET_M", -3.0, "minimum 0"),
        ("LAW_ELEV_LIM", 90.0, "maximum 45"),
        ("FS_MAX_PITCH", 1.0, "minimum 5"),
        ("AP_CONTROLLER", 7.0, "is not one of"),
        ("PID_DEPTH_KP", math.nan, "not a finite"),
        ("AP_TARGET_M", math.inf, "not a finite"),
    ]
    bad_targets = [900.0, -20.0, 50.5, math.nan, math.inf, -math.inf]
    answered = refused_ok = 0
    with children(tmp_path / "logs") as started:
        hub = Hub(free_udp_port())
        gcs = Gcs(hub, 255, KEY)
        try:
            gcs.hello()
            svc = service(
                started, tmp_path, hub.port,
                {"target_depth_m": 5.0, "link": {"signing_key_file": str(kf)}},
            )  # fmt: skip
            assert gcs.recv("HEARTBEAT"), svc.output()[-3000:]
            before = {name: gcs.param(name) for name, _, _ in bad_params}
            for name, value, bound in bad_params:
                gcs.param_set(name, value)
                pv = gcs.recv("PARAM_VALUE", lambda m: m.param_id == name)  # noqa: B023
                txt = gcs.recv("STATUSTEXT", lambda m: m.text.startswith(name))  # noqa: B023
                answered += pv is not None
                if pv is not None and txt is not None:
                    same = pv.param_value == pytest.approx(before[name])
                    refused_ok += same and bound in txt.text
                time.sleep(0.25)  # stay inside the STATUSTEXT budget (5/s)
            for depth in bad_targets:
                (gcs.target_local if depth != -20.0 else gcs.target_global)(depth)
                txt = gcs.recv("STATUSTEXT", lambda m: "Depth target refused" in m.text)
                pv = gcs.recv("PARAM_VALUE", lambda m: m.param_id == "AP_TARGET_M")
                answered += pv is not None
                if txt is not None and pv is not None:
                    named = "[0, 50]" in txt.text or "not finite" in txt.text
                    refused_ok += named and pv.param_value == pytest.approx(5.0)
                time.sleep(0.25)
            assert gcs.param("AP_TARGET_M") == pytest.approx(5.0)
        finally:
            gcs.close()
            hub.close()
        for child in reversed(started):
            child.stop()
    tried = len(bad_params) + len(bad_targets)
    c = service_counters(svc)["gcs"]
    assert answered == tried and refused_ok == tried, (answered, refused_ok, c)
    assert c["param_rejected"] == len(bad_params) and c["targets_rejected"] == len(bad_targets)
    rec = record.read(tmp_path / "autopilot.jsonl")
    assert {r["target_depth_m"] for r in rec} == {5.0}
    out_of_limits = commands_out_of_limits(rec)
    assert out_of_limits == 0
    reliability.add(
        "security: out-of-range params/targets",
        inputs_tried=tried,
        faults_injected=tried,
        survived=refused_ok == tried,
        commands_out_of_limits=out_of_limits,
        note=f"{refused_ok}/{tried} refused: PARAM_VALUE unchanged + STATUSTEXT naming the bound",
    )


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(60)
def test_vehicle_telemetry_must_be_signed_unless_configured(tmp_path: Path, reliability) -> None:
    """Unsigned (or wrongly signed) telemetry never reaches the controller: the stale-data
    failsafe holds the safe elevator; ``accept_unsigned_telemetry`` admits unsigned only."""
    kf = key_file(tmp_path, (PASSPHRASE + "\n").encode())
    cases = [  # (hub re-signs with, accept_unsigned_telemetry, expect control)
        (None, False, False),
        (WRONG_KEY, True, False),
        (None, True, True),
        (KEY, False, True),
    ]
    results = []
    received: list[int] = []
    for i, (resign, accept, expect) in enumerate(cases):
        run = tmp_path / f"run{i}"
        run.mkdir()
        with children(run / "logs") as started:
            sitl_port = free_udp_port()
            hub = Hub(sitl_port, resign_key=resign)
            try:
                svc = service(
                    started, run, hub.port,
                    {"target_depth_m": 5.0, "link": {"signing_key_file": str(kf),
                     "accept_unsigned_telemetry": accept}},
                )  # fmt: skip
                sitl(started, run, sitl_port, duration_s=4.0)
                time.sleep(4.5)
            finally:
                hub.close()
            for child in reversed(started):
                child.stop()
        c = service_counters(svc)
        rec = record.read(run / "autopilot.jsonl")
        control = sum(r["mode"] == "control" for r in rec)
        dropped = sum(v for k, v in c["service"].items() if k.endswith("_telemetry"))
        received.append(c["link"].get("rx_msgs", 0))
        results.append((expect, control, dropped, rec))
    for expect, control, dropped, rec in results:
        if expect:
            assert control > 40 and dropped == 0, (control, dropped)
        else:
            assert control == 0 and dropped > 100, (control, dropped)
            assert all(r["elevator_cmd_rad"] == 0.0 for r in rec)  # trim: the safe position
    injected = sum(d for e, _, d, _ in results if not e)
    reliability.add(
        "security: unsigned/wrong-key telemetry",
        inputs_tried=sum(received),
        faults_injected=injected,
        survived=all((c > 40) == e for e, c, _, _ in results),
        commands_out_of_limits=sum(commands_out_of_limits(rec) for *_, rec in results),
        note=f"{injected} untrusted vehicle messages dropped (safe elevator throughout); "
        "signed, or unsigned when allowed: controlled",
    )


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(60)
def test_key_file_modes_and_formats(tmp_path: Path, reliability) -> None:
    from MAVProxy.modules.mavproxy_signing import SigningModule

    # the passphrase form is MAVProxy's (and Mission Planner's) key derivation
    mavproxy_key = SigningModule.passphrase_to_key(None, "hunter2")
    assert parse_signing_key(b"hunter2\n") == (mavproxy_key, "passphrase")
    assert parse_signing_key(KEY.hex().upper().encode()) == (KEY, "hex")
    raw = bytes(range(32))
    assert parse_signing_key(raw) == (raw, "raw")
    with pytest.raises(ValueError):
        parse_signing_key(b"two\nlines\n")
    refused_modes = [0o644, 0o604, 0o620, 0o602, 0o666, 0o622]
    accepted_modes = [0o600, 0o400, 0o640]
    refused = started_ok = 0
    with children(tmp_path / "logs") as started:
        for mode in refused_modes:
            kf = key_file(tmp_path, b"hunter2\n", mode, name=f"k{mode:o}")
            svc = service(
                started, tmp_path, free_udp_port(), {"link": {"signing_key_file": str(kf)}},
                name=f"svc{mode:o}",
            )  # fmt: skip
            code = svc.wait(20)
            out = svc.output()
            # check-config (the unit's ExecStartPre) says the same before run is tried
            chk = subprocess.run(
                [*console_script("autopilot"), "check-config", str(tmp_path / f"svc{mode:o}.yaml")],
                capture_output=True, text=True, timeout=30,
            )  # fmt: skip
            refused += (
                code == 1 and str(kf) in out and f"mode {mode:04o}" in out
                and chk.returncode == 1 and f"mode {mode:04o}" in chk.stderr
            )  # fmt: skip
        for mode in accepted_modes:
            kf = key_file(tmp_path, b"hunter2\n", mode, name=f"k{mode:o}")
            hub = Hub(free_udp_port())
            gcs = Gcs(hub, 255, mavproxy_key)
            try:
                gcs.hello()
                svc = service(
                    started, tmp_path, hub.port, {"link": {"signing_key_file": str(kf)}},
                    name=f"svc{mode:o}",
                )  # fmt: skip
                hb = gcs.recv("HEARTBEAT", timeout_s=15)  # verified with the key
                started_ok += hb is not None and svc.poll() is None
            finally:
                gcs.close()
                hub.close()
            assert svc.stop() == 0
            assert stat.S_IMODE(kf.stat().st_mode) == mode
    assert refused == len(refused_modes) and started_ok == len(accepted_modes)
    reliability.add(
        "security: key file modes",
        inputs_tried=len(refused_modes) + len(accepted_modes),
        faults_injected=len(refused_modes),
        survived=True,
        note=f"{refused}/{len(refused_modes)} unsafe modes refused at start (exit 1, file and "
        f"mode named); {started_ok}/{len(accepted_modes)} safe modes ran signed",
    )


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_signing_timestamps_persist_across_a_restart(tmp_path: Path) -> None:
    kf = key_file(tmp_path, (PASSPHRASE + "\n").encode())
    state = tmp_path / "signing-ts"
    cfg = {"link": {"signing_key_file": str(kf), "signing_state_file": str(state)}}
    last_sent: list[int] = []
    first_sent: list[int] = []
    saved: list[int] = []
    for run in range(2):
        with children(tmp_path / f"logs{run}") as started:
            hub = Hub(free_udp_port())
            try:
                svc = service(started, tmp_path, hub.port, cfg, name=f"svc{run}")
                end = time.monotonic() + 15
                while time.monotonic() < end and len(hub.from_service) < 20:
                    time.sleep(0.05)
            finally:
                hub.close()
            assert svc.stop() == 0
        ts = []
        for data in hub.from_service:
            lo, hi = struct.unpack("<IH", data[-12:-6])
            ts.append(lo + (hi << 32))
        assert ts == sorted(ts) and len(set(ts)) == len(ts)
        first_sent.append(ts[0])
        last_sent.append(ts[-1])
        saved.append(int(state.read_text()))
        assert saved[-1] > ts[-1]  # the reservation is ahead of everything sent
    # the second run starts at or above the reservation the first one persisted
    assert first_sent[1] >= saved[0] > last_sent[0]


def test_outgoing_timestamps_track_time_so_a_late_peer_accepts_them(tmp_path: Path) -> None:
    """pymavlink alone advances the timestamp by 1 (10 us) per frame: after ten minutes at
    ~100 frames/s a service would be ~9.9 minutes behind, and a GCS that joins then refuses
    the "new stream" (more than a minute older than its own clock). The link's clock runs
    on the monotonic clock instead, and never goes back even when the wall clock does."""
    from autopilot.link import Link
    from autopilot.signing import SigningClock

    t = [0.0]
    link = Link("udpout:127.0.0.1:9", on_message=lambda m, t_rx: None)
    wire: list[bytes] = []
    link._write = wire.append  # type: ignore[method-assign]
    link.setup_signing(KEY, accept_unsigned=True)
    assert link.signing_clock is not None
    start = link.signing_clock.now()
    link.signing_clock = SigningClock(start, now=lambda: t[0])
    for _ in range(100):
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
    t[0] = 600.0  # ten minutes later
    link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
    late = mavlink.MAVLink(None, 255, 190)  # a GCS whose clock is 10 minutes on
    late.robust_parsing = True
    late.signing.secret_key = KEY
    late.signing.timestamp = start + 600 * TS_PER_S
    assert [m.get_type() for m in late.parse_buffer(wire[-1])] == ["HEARTBEAT"]
    stamps = [struct.unpack("<IH", w[-12:-6]) for w in wire]
    values = [lo + (hi << 32) for lo, hi in stamps]
    assert values == sorted(set(values))  # strictly increasing
    t[0] = 599.0  # a monotonic clock never does this, but the timestamps still hold
    link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 3, 3))
    lo, hi = struct.unpack("<IH", wire[-1][-12:-6])
    assert lo + (hi << 32) == values[-1] + 1


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_udpin_replies_are_not_redirected_by_unsigned_or_wrong_key_senders(
    tmp_path: Path, reliability
) -> None:
    """On ``udpin`` the service answers the last sender; a sender of garbage, an unsigned
    or a wrong-key frame must not become that sender (it would receive the elevator
    commands and the genuine GCS nothing)."""
    import yaml

    kf = key_file(tmp_path, (PASSPHRASE + "\n").encode())
    port = free_udp_port()
    cfg = tmp_path / "udpin.yaml"
    cfg.write_text(yaml.safe_dump({"link": {"signing_key_file": str(kf)}}))
    argv = service_argv(cfg, f"udpin:127.0.0.1:{port}", clock="wall")
    forged = []
    for key in (None, WRONG_KEY):
        enc = mavlink.MAVLink(None, 255, 190)
        if key is not None:
            enc.signing.secret_key, enc.signing.sign_outgoing = key, True
            enc.signing.timestamp = int((time.time() - SIGNING_EPOCH) * TS_PER_S)
        forged.append(bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(enc)))
    forged.append(b"\xfd\x09garbage-that-is-not-mavlink")
    with children(tmp_path / "logs") as started:
        svc = start(started, "autopilot", argv, tmp_path)
        good = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        good.setup_signing(KEY, sign_outgoing=True)
        attackers = []
        try:
            deadline = time.monotonic() + 15
            hb = None
            while hb is None and time.monotonic() < deadline:
                good.mav.heartbeat_send(6, 8, 0, 0, 0)
                hb = good.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            assert hb is not None, svc.output()[-3000:]
            for data in forged:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                s.setblocking(False)
                for _ in range(20):
                    s.sendto(data, ("127.0.0.1", port))
                attackers.append(s)
            got_good = 0
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                got_good += good.recv_match(blocking=True, timeout=0.1) is not None
            got_attackers = 0
            for s in attackers:
                with contextlib.suppress(BlockingIOError):
                    while s.recv(65535):
                        got_attackers += 1
        finally:
            good.close()
            for s in attackers:
                s.close()
        assert svc.stop() == 0
    assert got_attackers == 0 and got_good >= 5, (got_attackers, got_good)
    reliability.add(
        "security: udpin reply hijack",
        inputs_tried=20 * len(forged),
        faults_injected=20 * len(forged),
        survived=got_attackers == 0 and got_good >= 5,
        note=f"unsigned/wrong-key/garbage senders got {got_attackers} datagrams; "
        f"the signed GCS kept receiving ({got_good} in 1.5 s)",
    )


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(90)
def test_mavproxy_with_the_same_passphrase_interoperates_a_wrong_one_does_not(
    tmp_path: Path, reliability
) -> None:
    """MAVProxy itself as the GCS: ``signing key PASSPHRASE`` and ``set allow_unsigned 0``
    (it then shows only frames that verify). The same passphrase in the service's key file:
    the parameter table arrives and ``param set`` is obeyed; a wrong passphrase and no
    signing are refused and counted."""
    import signal as sig
    import sys

    import yaml

    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("mavproxy.py not installed")
    kf = key_file(tmp_path, b"sea-trial-key-1\n")
    port = free_udp_port()
    log = tmp_path / "mavproxy.log"
    out = open(log, "wb")  # noqa: SIM115 - closed below
    argv = [
        sys.executable, str(mavproxy), f"--master=udpin:127.0.0.1:{port}", "--no-state",
        "--default-modules=param,signing", "--target-system=1", "--target-component=191",
    ]  # fmt: skip
    mp = subprocess.Popen(
        argv, stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT,
        start_new_session=True, cwd=tmp_path,
    )  # fmt: skip

    def cmd(line: str) -> None:
        assert mp.stdin is not None
        mp.stdin.write((line + "\n").encode())
        mp.stdin.flush()

    def seen(text: str, timeout_s: float = 20.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            out.flush()
            if re.search(text, log.read_text(errors="replace")):
                return True
            time.sleep(0.1)
        return False

    cfg = tmp_path / "svc.yaml"
    cfg.write_text(yaml.safe_dump({"target_depth_m": 5.0, "link": {"signing_key_file": str(kf)}}))
    svc_argv = service_argv(
        cfg, f"udpout:127.0.0.1:{port}", clock="wall", record_path=tmp_path / "svc.jsonl"
    )
    try:
        cmd("set allow_unsigned 0")
        cmd("signing key sea-trial-key-1")
        with children(tmp_path / "logs") as started:
            svc = start(started, "autopilot", svc_argv, tmp_path)
            table = seen(r"Received \d+ parameters")  # signed both ways
            cmd("param set AP_TARGET_M 7")
            obeyed = seen(r"Depth target 7\.00 m \(param\)")
            cmd("signing key wrong-passphrase")
            cmd("param set AP_TARGET_M 9")
            time.sleep(1.0)
            cmd("signing disable")
            cmd("param set AP_TARGET_M 11")
            time.sleep(1.0)
            cmd("signing key sea-trial-key-1")
            cmd("param set AP_TARGET_M 12")
            obeyed_again = seen(r"Depth target 12\.00 m \(param\)")
            assert svc.stop() == 0
    finally:
        if mp.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(mp.pid, sig.SIGTERM)
            try:
                mp.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(mp.pid, sig.SIGKILL)
                mp.wait(5)
        out.close()
    text = log.read_text(errors="replace")
    c = service_counters(svc)["gcs"]
    in_force = {r["target_depth_m"] for r in record.read(tmp_path / "svc.jsonl")}
    assert table and obeyed and obeyed_again, text[-3000:]
    assert c.get("refused_badsig_param_set", 0) >= 1 and c.get("refused_unsigned_param_set", 0) >= 1
    assert not in_force & {9.0, 11.0} and {5.0, 7.0, 12.0} <= in_force
    reliability.add(
        "security: MAVProxy signing interop",
        inputs_tried=4,
        faults_injected=2,
        survived=True,
        note="same passphrase: table fetched, param set obeyed (MAVProxy allow_unsigned 0); "
        f"wrong passphrase {c['refused_badsig_param_set']} and unsigned "
        f"{c['refused_unsigned_param_set']} PARAM_SET refused",
    )
