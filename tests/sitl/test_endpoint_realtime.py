"""auv-sitl in real-time mode over real UDP: identity, message rates, commands, --out mirrors."""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from auv_lab.processes import Child, children, free_udp_port, start, wait_for
from tests.support.sitl_harness import Client, mavlink, output, start_sitl, write_scenario

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(30)]

ID = mavlink
HOLD = {
    "name": "rt",
    "duration_s": 120.0,
    "noise": True,
    "initial": {"depth_m": 5.0, "pitch_deg": 0.0, "speed_mps": 1.5},
    "events": [],
}
TOLERANCE = 0.10  # a stream's rate is within 10 % of what was asked


RT = tuple[Child, Client, socket.socket]


@pytest.fixture
def rt(tmp_path: Path) -> Iterator[RT]:
    """A real-time SITL, a client on --listen, and a socket that is its ``--out`` peer."""
    out_port = free_udp_port()
    scen = write_scenario(tmp_path / "rt.yaml", HOLD)
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out_sock,
        children(tmp_path / "logs") as kids,
    ):
        out_sock.bind(("127.0.0.1", out_port))
        args = ["--scenario", str(scen), "--out", f"udpout:127.0.0.1:{out_port}"]
        child, port = start_sitl(kids, tmp_path / "logs", args)
        with Client(port) as client:
            yield child, client, out_sock


def _stamp_s(t: float, m: Any) -> float:
    """The vehicle's own send time of ``m`` (``time_boot_ms`` / ``time_usec``), so a rate
    is the vehicle's schedule, not the delivery jitter of a busy machine; the arrival time
    for a message without a stamp."""
    if hasattr(m, "time_boot_ms"):
        return m.time_boot_ms / 1000.0
    if hasattr(m, "time_usec"):
        return m.time_usec / 1e6
    return t


def _rates(msgs: list[tuple[float, Any]]) -> dict[str, float]:
    """Messages per second by type, from first to last of each type (vehicle stamps)."""
    times: dict[str, list[float]] = {}
    for t, m in msgs:
        times.setdefault(m.get_type(), []).append(_stamp_s(t, m))
    return {k: (len(v) - 1) / (v[-1] - v[0]) for k, v in times.items() if len(v) > 2}


def test_heartbeat_is_an_ardusub_submarine_from_1_1(rt: RT) -> None:
    _, client, _ = rt
    client.connect()
    hb = client.wait_for("HEARTBEAT", 3.0)
    assert hb is not None
    assert hb.type == ID.MAV_TYPE_SUBMARINE
    assert hb.autopilot == ID.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.base_mode & ID.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == 19  # ArduSub MANUAL


def test_message_intervals_are_honoured_within_ten_percent(rt: RT) -> None:
    _, client, _ = rt
    client.connect()
    asked = {ID.MAVLINK_MSG_ID_ATTITUDE: 50.0, ID.MAVLINK_MSG_ID_SCALED_PRESSURE2: 25.0}
    for msg_id, hz in asked.items():
        client.set_interval(msg_id, 1e6 / hz)
    client.set_interval(ID.MAVLINK_MSG_ID_VFR_HUD, -1)  # disabled
    client.set_interval(12345, 100_000)  # not a message this vehicle streams
    got = client.collect_until(lambda ms: sum(m.get_type() == "COMMAND_ACK" for m in ms) >= 4)
    acks = [m for _, m in got if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [ID.MAV_RESULT_ACCEPTED] * 3 + [ID.MAV_RESULT_DENIED]
    rates = _rates(client.collect(3.0))
    assert rates["ATTITUDE"] == pytest.approx(50.0, rel=TOLERANCE)
    assert rates["SCALED_PRESSURE2"] == pytest.approx(25.0, rel=TOLERANCE)
    assert rates["GLOBAL_POSITION_INT"] == pytest.approx(3.0, rel=TOLERANCE)  # ArduSub default
    assert rates["SERVO_OUTPUT_RAW"] == pytest.approx(2.0, rel=TOLERANCE)
    assert "VFR_HUD" not in rates
    # 0 returns a message to its default rate.
    client.set_interval(ID.MAVLINK_MSG_ID_ATTITUDE, 0)
    client.collect(0.2)
    assert _rates(client.collect(2.0))["ATTITUDE"] == pytest.approx(10.0, rel=TOLERANCE)


def test_time_boot_ms_follows_the_wall_clock(rt: RT) -> None:
    _, client, _ = rt
    client.connect()
    client.set_interval(ID.MAVLINK_MSG_ID_SYSTEM_TIME, 100_000)
    client.collect(0.2)
    stamps = [(t, m.time_boot_ms) for t, m in client.collect(3.0) if m.get_type() == "SYSTEM_TIME"]
    assert len(stamps) >= 15
    # arrival minus stamp = the clocks' offset + a delivery delay that is never negative:
    # the smallest of each third is the offset (a busy machine only delays some messages)
    third = len(stamps) // 3
    offsets = [t * 1000.0 - ms for t, ms in stamps]
    first, last = min(offsets[:third]), min(offsets[-third:])
    span_ms = stamps[-1][1] - stamps[0][1]
    assert span_ms > 1000.0, stamps  # it counts on ...
    assert abs(last - first) < TOLERANCE * span_ms, (first, last, span_ms)  # ... with the wall


def test_do_set_servo_acked_and_reported_and_out_link_mirrors_and_commands(
    rt: RT,
) -> None:
    _, client, out_sock = rt
    out_sock.settimeout(3.0)
    # Before any peer on --listen, the vehicle heartbeats to its --out links.
    parser = ID.MAVLink(None, 255, 190)
    data, sitl_addr = out_sock.recvfrom(65535)
    assert [m.get_type() for m in parser.parse_buffer(data) or []] == ["HEARTBEAT"]
    client.connect()
    client.set_interval(ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000)
    client.set_servo(1650)
    ack = client.wait_for("COMMAND_ACK", 2.0, lambda m: m.command == ID.MAV_CMD_DO_SET_SERVO)
    assert ack is not None and ack.result == ID.MAV_RESULT_ACCEPTED
    servo = client.wait_for("SERVO_OUTPUT_RAW", 2.0, lambda m: m.servo9_raw == 1650)
    assert servo is not None
    # The --out peer sees the same telemetry and may command too (as a GCS would).
    got = set()
    end = time.monotonic() + 2.0
    while time.monotonic() < end and not {"ATTITUDE", "SERVO_OUTPUT_RAW"} <= got:
        data = out_sock.recv(65535)
        got |= {m.get_type() for m in parser.parse_buffer(data) or []}
    assert {"ATTITUDE", "SERVO_OUTPUT_RAW"} <= got
    gcs = ID.MAVLink(None, 255, 190)
    cmd = ID.MAVLink_command_long_message(1, 1, ID.MAV_CMD_DO_SET_SERVO, 0, 9, 1350, 0, 0, 0, 0, 0)
    out_sock.sendto(cmd.pack(gcs), sitl_addr)
    servo = client.wait_for("SERVO_OUTPUT_RAW", 2.0, lambda m: m.servo9_raw == 1350)
    assert servo is not None


def test_mavproxy_on_an_out_link_detects_an_armed_ardusub_in_manual(tmp_path: Path) -> None:
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("mavproxy.py is not installed in this environment")
    out_port = free_udp_port()
    with children(tmp_path / "logs") as kids:
        start_sitl(kids, tmp_path / "logs", ["--out", f"udpout:127.0.0.1:{out_port}"])
        argv = [
            str(mavproxy),
            "--master",
            f"udpin:127.0.0.1:{out_port}",
            "--non-interactive",
            "--state-basedir",
            str(tmp_path),
        ]
        mp = start(kids, "mavproxy", argv, tmp_path / "logs")
        seen = wait_for(
            lambda: all(s in output(mp) for s in ("Detected vehicle 1:1", "Mode MANUAL")), 20.0
        )
        assert seen, output(mp)
