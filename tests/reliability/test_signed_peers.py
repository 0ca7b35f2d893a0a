"""Who the signing service talks to: ``udpin`` replies not redirected by unsigned, wrong-key
or garbage senders; MAVProxy with the same passphrase interoperates, a wrong one does not
(the real ``autopilot run`` and ``mavproxy.py``, :mod:`tests.support.signed_link`)."""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from autopilot.link import mavlink
from autopilot.signing import SIGNING_EPOCH, TS_PER_S
from auv_common import record
from auv_lab.processes import children, free_udp_port, start
from tests.support.flight import service_argv, service_counters
from tests.support.signed_link import (
    KEY,
    PASSPHRASE,
    WRONG_KEY,
    key_file,
)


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
