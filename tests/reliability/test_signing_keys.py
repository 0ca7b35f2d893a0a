"""The signing key and timestamps: unsafe key-file modes refused at start, the key formats,
outgoing timestamps persisted across a restart and tracking the clock (the real
``autopilot run``, :mod:`tests.support.signed_link`)."""

from __future__ import annotations

import os
import stat
import struct
import subprocess
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from autopilot.link import mavlink
from autopilot.signing import TS_PER_S, parse_signing_key
from auv_lab.processes import children, console_script, free_udp_port
from tests.support.signed_link import (
    KEY,
    PASSPHRASE,
    Gcs,
    Hub,
    key_file,
    service,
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
