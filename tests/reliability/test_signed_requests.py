"""Ground-station requests to a signing service: signed ones from an allowed system obeyed;
unsigned, wrong-key, foreign-sysid and replayed ones refused and counted; out-of-range
values and targets refused with the bound named. The real ``autopilot run`` over loopback
UDP through the signed-link rig (:mod:`tests.support.signed_link`)."""

from __future__ import annotations

import math
import os
import socket
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from autopilot.link import mavlink
from autopilot.signing import SIGNING_EPOCH, TS_PER_S
from auv_common import record
from auv_lab.processes import children, free_udp_port
from tests.support.flight import commands_out_of_limits, service_counters
from tests.support.signed_link import (
    KEY,
    PASSPHRASE,
    WRONG_KEY,
    Gcs,
    Hub,
    check_service_frames,
    key_file,
    replayable,
    service,
    sitl,
)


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
