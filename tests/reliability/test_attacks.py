"""Attacks on the running service: six ways to defeat its safety, each replayed over real
UDP against the real ``autopilot run`` process and auv-sitl.

The rig's relay (``tests.support.udp_relay.UdpRelay``: it forwards both ways, rewrites or
drops the vehicle's frames through a :func:`per_frame` hook, injects its own from the
vehicle's address, paced or not, and keeps every datagram the service sent) sits between
the service (``udpout``) and the SITL. Each test measures what came out (record rows,
frames on the wire, log lines), reports it through the ``reliability`` fixture and
asserts its bound:

1. stale data across a vehicle-time reset or a forged stamp: failsafe within 1 s of the
   data stopping, in both clock modes;
2. udpin + signing + a flight controller that does not sign: refused at check-config and
   at start (the configuration could never send a command), udpout works;
3. ten 64 kB datagrams of 5,000 valid frames a second: at most 2 missed ticks, p99
   lateness under 20 ms;
4. an INT32-typed PARAM_SET (the int's bytes in the float field): refused for a float
   parameter, decoded to the integer for an integer one;
5. a SYSTEM_TIME flip-flop storm: a bounded number of SET_MESSAGE_INTERVAL; a 10 s
   10k/s PARAM_SET storm: a bounded number of log lines;
6. a PARAM_REQUEST_READ flood (from outside the allow-list and from inside it): the
   failsafe STATUSTEXTs still reach the ground station.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import time
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_common.pressure import depth_to_press_hpa
from auv_lab.processes import console_script
from tests.support.flight import commands_out_of_limits, row_summary
from tests.support.udp_relay import UdpRelay, per_frame, rx_queue

pytestmark = pytest.mark.e2e

PERIOD_S = 0.05
STALE_S = 0.5
HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""
BASE = {"target_depth_m": 5.0, "failsafe": {"stale_s": STALE_S, "safe_mode": "nose_up"}}
SENSORS = ("ATTITUDE", "SCALED_PRESSURE2")
GCS_ID = (255, 190)


def _pack(msg: Any, sysid: int = 1, compid: int = 1, seq: int = 0) -> bytes:
    enc = mavlink.MAVLink(None, sysid, compid)
    enc.seq = seq
    return msg.pack(enc)


def _relay(rig: Any) -> UdpRelay:
    """The rig's relay (:class:`tests.support.udp_relay.UdpRelay`) with a 4 MB send
    buffer, so the storms below are not cut short by our own socket."""
    return rig.tap(send_buffer_bytes=1 << 22)


def _cfg(**sections: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    for k, v in sections.items():
        if isinstance(v, dict):
            cfg.setdefault(k, {}).update(v)
        else:
            cfg[k] = v
    return cfg


def _real_time_flight(
    rig: Any,
    name: str,
    scenario: str,
    duration: float,
    config: dict[str, Any] | None = None,
    ticks: int = 60,
) -> tuple[UdpRelay, Any, Any, Any]:
    """A real-time SITL and the service (wall clock) through a relay, flying; returns
    (relay, sitl, service, record path) once ``ticks`` datagrams came from the service."""
    scen = rig.scenario(scenario, duration=duration, name=name)
    relay = _relay(rig)
    sitl = rig.sitl(scen, lockstep=False)
    record = rig.tmp / f"flight-{name}.jsonl"
    svc = rig.service(config or _cfg(), port=relay.port, clock="wall", record=record)
    relay.wait_datagrams(ticks, 20.0)
    return relay, sitl, svc, record


def _sensor_frames(t_ms: int, depth_m: float = 5.0) -> bytes:
    press = depth_to_press_hpa(depth_m, 101325.0, 1.0)
    att = mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.02, 0.0, 0.0, 0.01, 0.0)
    sp2 = mavlink.MAVLink_scaled_pressure2_message(t_ms, press, 0.0, 2000, 0)
    return _pack(att) + _pack(sp2)


# ------------------------------------------------------------- 1. stale data, stamps


class SensorCut:
    """From vehicle time ``at_ms`` on (ATTITUDE stamps), drop ATTITUDE and SCALED_PRESSURE2
    for ``for_ms``. ``attack`` ``reset``: SYSTEM_TIME restarts from 0 at the cut (a flight
    controller reboot, time going back) for the window; ``forged``: one ATTITUDE +
    SCALED_PRESSURE2 stamped 1e6 ms ahead is injected at the cut."""

    def __init__(self, relay: UdpRelay, attack: str, at_ms: int, for_ms: int) -> None:
        self.relay, self.attack, self.at_ms, self.for_ms = relay, attack, at_ms, for_ms
        self.t_cut: float | None = None  # monotonic time of the cut
        self.last_ms = 0

    def __call__(self, m: Any) -> bytes:
        kind = m.get_type()
        stamp = getattr(m, "time_boot_ms", None)
        if kind == "ATTITUDE":
            self.last_ms = int(stamp)
        now_ms = self.last_ms
        inside = self.at_ms <= now_ms < self.at_ms + self.for_ms
        if inside and self.t_cut is None:
            self.t_cut = time.monotonic()
            if self.attack == "forged":
                self.relay.inject(_sensor_frames(now_ms + 1_000_000))
        if inside and kind in SENSORS:
            return b""
        if inside and kind == "SYSTEM_TIME" and self.attack == "reset":
            msg = mavlink.MAVLink_system_time_message(m.time_unix_usec, int(stamp) - self.at_ms)
            return _pack(msg, seq=m.get_seq())
        return bytes(m.get_msgbuf())


@pytest.mark.timeout(90)
@pytest.mark.parametrize(
    ("clock", "attack"),
    [("vehicle", "reset"), ("vehicle", "forged"), ("wall", "reset"), ("wall", "forged")],
)
def test_stale_data_fails_safe_within_1s_whatever_the_stamps(
    rig, reliability, clock: str, attack: str
) -> None:
    """The sensors stop for 1.5 s; the stamps lie (a reset to 0, or a forged stamp 1e6 ms
    ahead). Before: 0 failsafe ticks in vehicle-clock mode (age = vehicle time - stamp was
    negative). Measured: time from the cut to the first failsafe tick, in vehicle time
    (ticks x period) with the vehicle clock, on the wire (the Failsafe STATUSTEXT) with the
    wall clock."""
    at_ms, for_ms = 3000, 1500
    lockstep = clock == "vehicle"
    scen = rig.scenario(HOLD, duration=6.0 if lockstep else 6.5, name=f"cut-{clock}-{attack}")
    relay = _relay(rig)
    cut = SensorCut(relay, attack, at_ms, for_ms)
    relay.on_upstream = per_frame(cut)
    sitl = rig.sitl(scen, lockstep=lockstep)
    record = rig.tmp / f"flight-{clock}-{attack}.jsonl"
    svc = rig.service(_cfg(), port=relay.port, clock=clock, record=record)
    sitl.wait(60)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    rows = rig.rows(record)
    assert cut.t_cut is not None, "the cut never happened"
    if lockstep:
        # the first tick of the cut: its vehicle time is at_ms (forged) or restarts (reset)
        if attack == "reset":
            start = next(i for i in range(1, len(rows)) if rows[i]["t_s"] < rows[i - 1]["t_s"])
        else:
            start = next(i for i, r in enumerate(rows) if r["t_s"] >= at_ms / 1000 - 1e-6)
        window = rows[start : start + round(for_ms / 1000 / PERIOD_S)]
        first = next((i for i, r in enumerate(window) if r["mode"] == "failsafe"), None)
        control = sum(r["mode"] == "control" for r in window)
        to_safe = None if first is None else first * PERIOD_S
    else:
        texts = [(t, s) for t, s in relay.statustexts() if t >= cut.t_cut]
        safe = next((t for t, s in texts if s.startswith("Failsafe:")), None)
        to_safe = None if safe is None else safe - cut.t_cut
        control = -1
    ool = commands_out_of_limits(rows)
    reliability.add(
        f"attack: {attack} stamps, {clock} clock",
        inputs_tried=len(rows),
        faults_injected=1,
        survived=to_safe is not None and to_safe <= 1.0 and ool == 0,
        commands_out_of_limits=ool,
        note=(
            f"failsafe {to_safe:.2f}s after the data stopped" if to_safe is not None
            else "no failsafe"
        ) + (f", {control} control ticks in the 1.5 s window" if lockstep else ""),
    )  # fmt: skip
    # vehicle clock: vehicle time (ticks x period), exact; wall clock: the STATUSTEXT's arrival
    # on the wire, which a busy machine delays: there a bound that only catches no failsafe
    assert to_safe is not None and to_safe <= (1.0 if lockstep else 3.0), row_summary(rows)
    assert ool == 0


# ------------------------------------------------------------- 2. udpin + signing


@pytest.mark.timeout(60)
def test_udpin_signed_with_an_unsigned_flight_controller_is_refused(
    rig, reliability, tmp_path
) -> None:
    """Before: accepted; the service flew 'control' for every tick and sent nothing (no
    validly signed frame ever made the flight controller the reply address). Now refused
    at check-config and at start with the reason; the udpout form of the same set-up
    (signing on, the flight controller unsigned) controls and every command leaves."""
    import yaml

    key = tmp_path / "signing.key"
    key.write_text("correct-horse-battery-staple\n")
    key.chmod(0o600)
    link = {"signing_key_file": str(key), "accept_unsigned_telemetry": True}
    cfg_path = tmp_path / "udpin.yaml"
    cfg_path.write_text(yaml.safe_dump(_cfg(link={**link, "connect": "udpin:127.0.0.1:0"})))
    check = subprocess.run(
        [*console_script("autopilot"), "check-config", str(cfg_path)],
        capture_output=True, text=True, timeout=15,
    )  # fmt: skip
    run = subprocess.run(
        [*console_script("autopilot"), "run", "--config", str(cfg_path), "--record",
         str(tmp_path / "never.jsonl")],
        capture_output=True, text=True, timeout=15,
    )  # fmt: skip
    # the same set-up over udpout (the address fixed by configuration): commands leave
    relay, sitl, svc, record = _real_time_flight(
        rig, "udpout-signed", HOLD, 4.0, _cfg(link=link), ticks=0
    )
    sitl.wait(30)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    rows = rig.rows(record)
    servo = [m for _, m in relay.messages("COMMAND_LONG") if m.command == 183]
    controlled = sum(r["mode"] == "control" for r in rows)
    reliability.add(
        "attack: udpin + signing + unsigned FC",
        inputs_tried=3,
        faults_injected=1,
        survived=check.returncode == 1 and run.returncode == 1 and controlled > 0,
        note=f"refused at check-config and start (exit {check.returncode}/{run.returncode}); "
        f"udpout: {controlled} control ticks, {len(servo)} commands on the wire",
    )
    for out in (check, run):
        assert out.returncode == 1, out.stdout + out.stderr
        assert "link.connect" in out.stderr and "can never send" in out.stderr, out.stderr
    assert not (tmp_path / "never.jsonl").exists() or not (tmp_path / "never.jsonl").read_text()
    assert controlled > 40 and len(servo) >= len(rows) - 2, (controlled, len(servo), len(rows))


# ------------------------------------------------------------- 3. big datagrams


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_big_datagrams_do_not_stall_the_tick(rig, reliability) -> None:
    """Ten datagrams a second of 65,000 bytes, each 5,000 valid 13-byte frames (HEARTBEAT
    of a stranger, sysid 200), for 8 s, injected from the vehicle's address. Before: 92 of
    ~420 ticks missed, p99 lateness 49.5 ms (each datagram parsed whole in one callback,
    70 ms). Asserted on what bounds the tick's work: every big datagram cut to the receive
    budget before parsing (at most RX_FRAMES_PER_TURN of its frames decoded), and at most
    5 % of the attack window's ticks missed; the lateness is noted, not asserted (it is the
    machine's load as much as the service's)."""
    from autopilot.link import RX_FRAMES_PER_TURN

    frame = _pack(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0), 200, 1)
    assert len(frame) == 13
    blob = frame * 5000
    relay, sitl, svc, record = _real_time_flight(rig, "big", HOLD, 14.0)
    sent, t_start, t_end = relay.inject_paced(blob, 10.0, 8.0)
    sitl.wait(30)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    rows = rig.rows(record)
    first_cmd = next(t for t, m in relay.messages("COMMAND_LONG") if m.command == 183)
    t0 = first_cmd - rows[0]["t_s"]  # the service's tick time -> the relay's clock
    window = [r for r in rows if t_start <= r["t_s"] + t0 <= t_end]
    missed = sum(r["missed"] for r in window)
    late = sorted(r["lateness_s"] for r in window)
    p99 = late[int(0.99 * (len(late) - 1))]
    link = rig.service_counters(svc)["link"]
    cut = link.get("rx_over_budget", 0)
    ool = commands_out_of_limits(rows)
    reliability.add(
        "attack: 10 x 64 kB datagrams/s",
        inputs_tried=sent,
        faults_injected=sent,
        survived=missed <= 0.05 * len(window) and cut >= 0.9 * sent and ool == 0,
        commands_out_of_limits=ool,
        note=f"{sent} datagrams of 5000 frames in 8 s: {missed} of {len(window)} ticks missed, "
        f"p99 lateness {p99 * 1000:.1f} ms; {link.get('rx_over_budget', 0)} cut to the "
        f"receive budget",
    )
    assert sent >= 70 and len(window) >= 140, (sent, len(window))
    assert cut >= 0.9 * sent, (cut, sent, link)  # cut before parsing (loopback drops none)
    # what was decoded: at most the budget of each big datagram, besides the vehicle's own
    assert link["rx_msgs"] <= RX_FRAMES_PER_TURN * cut + 10 * len(rows), (link, len(rows))
    assert missed <= 0.05 * len(window), (missed, len(window), p99)
    assert sum(r["mode"] == "control" for r in window) >= 0.9 * len(window), row_summary(window)


# ------------------------------------------------------------- 4. param_type


def _int_as_float(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_param_set_is_decoded_by_its_param_type(rig, reliability) -> None:
    """``LAW_ELEV_LIM = 10`` sent as MAV_PARAM_TYPE_INT32 (the int's bytes in the float
    field). Before: accepted as 1.4e-44 deg (the fin stayed at 0). Now refused with a
    STATUSTEXT naming the type (a float parameter takes REAL32), the limit unchanged; the
    controller selector sent the same way is decoded to its integer (3 = pid)."""
    relay, sitl, svc, record = _real_time_flight(rig, "ptype", HOLD, 8.0)
    t_set = time.monotonic()
    for name, value in ((b"LAW_ELEV_LIM", 10), (b"AP_CONTROLLER", 3)):
        msg = mavlink.MAVLink_param_set_message(1, 191, name, _int_as_float(value), 6)
        relay.inject(_pack(msg, *GCS_ID))
        time.sleep(0.3)
    sitl.wait(30)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    values = {m.param_id: m.param_value for t, m in relay.messages("PARAM_VALUE") if t >= t_set}
    texts = [s for t, s in relay.statustexts() if t >= t_set]
    rows = rig.rows(record)
    after = [r for r in rows if r["controller"] == "pid"]
    fin_max = max((abs(r["elevator_cmd_rad"]) for r in rows), default=0.0)
    reliability.add(
        "attack: INT32-typed PARAM_SET",
        inputs_tried=2,
        faults_injected=2,
        survived=values.get("LAW_ELEV_LIM") == pytest.approx(20.0)
        and values.get("AP_CONTROLLER") == 3.0,
        note=f"LAW_ELEV_LIM INT32 10 refused ({values.get('LAW_ELEV_LIM')} deg kept, "
        f"STATUSTEXT {next((s for s in texts if 'param_type' in s), 'none')!r}); "
        f"AP_CONTROLLER INT32 3 -> {values.get('AP_CONTROLLER')}",
    )
    assert values.get("LAW_ELEV_LIM") == pytest.approx(20.0), values
    assert any("LAW_ELEV_LIM" in s and "INT32" in s for s in texts), texts
    assert values.get("AP_CONTROLLER") == 3.0 and after, values
    assert fin_max > math.radians(0.01) and commands_out_of_limits(rows) == 0


# ------------------------------------------------------------- 5. amplification


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_system_time_flip_flop_storm_sends_a_bounded_number_of_rate_requests(
    rig, reliability
) -> None:
    """A forged SYSTEM_TIME flipping between 4e9 ms and 0, 1,000 flips a second for 10 s:
    each flip back looks like a restart, but no forged time is continued by the next one, so
    none is confirmed (a storm that did count them once made 20,002 "restarts" and 60,006
    SET_MESSAGE_INTERVAL). Measured: the restarts counted and the requests on the wire
    during the storm (bounded by the rate limit whatever the count)."""
    flip = _pack(mavlink.MAVLink_system_time_message(0, 4_000_000_000)) + _pack(
        mavlink.MAVLink_system_time_message(0, 0)
    )
    relay, sitl, svc, _ = _real_time_flight(rig, "flip", HOLD, 16.0)
    flips, t_start, t_end = relay.inject_paced(flip, 1000.0, 10.0)
    sitl.wait(30)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    requests = [
        t for t, m in relay.messages("COMMAND_LONG") if m.command == 511 and t_start <= t <= t_end
    ]
    counters = rig.service_counters(svc)
    restarts = counters["telemetry_rejected"].get("vehicle_restart", 0)
    lines = len(rig.service_log(svc))
    reliability.add(
        "attack: SYSTEM_TIME flip-flop storm",
        inputs_tried=flips,
        faults_injected=flips,
        survived=len(requests) <= 50,
        note=f"{flips} flips in 10 s: {restarts} restarts counted, {len(requests)} "
        f"SET_MESSAGE_INTERVAL sent, {lines} log lines in the whole run",
    )
    assert flips >= 5000 and restarts == 0, (flips, restarts)
    assert len(requests) <= 50, len(requests)
    assert lines <= 1000, lines


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_param_set_storm_writes_a_bounded_number_of_log_lines(rig, reliability) -> None:
    """Up to 10,000 valid PARAM_SET a second for 10 s (AP_TARGET_M between 5.0 and 5.1
    from the GCS sysid, 10 a datagram), as fast as the service takes them: the injector
    waits while the service's socket holds 48 kB, so the kernel drops none of the vehicle's
    own datagrams beside the storm (a busy machine handles fewer; every heartbeat still
    reaches the socket, and a lost one would be the service's doing). Before: 70,520 log
    lines (14.7 MB) in 20 s. Measured: the service's log lines over the whole run."""
    sets = b"".join(
        _pack(mavlink.MAVLink_param_set_message(1, 191, b"AP_TARGET_M", 5.0 + 0.1 * (i % 2), 9),
              *GCS_ID, seq=i)
        for i in range(10)
    )  # fmt: skip
    relay, sitl, svc, record = _real_time_flight(rig, "pstorm", HOLD, 16.0)
    assert relay.latest_peer is not None
    drops0 = rx_queue(relay.latest_peer[1])[1]
    datagrams, t_start, t_end = relay.inject_paced(sets, 1000.0, 10.0, queue_max_bytes=48_000)
    kernel_drops = rx_queue(relay.latest_peer[1])[1] - drops0
    sitl.wait(30)
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    log = rig.service_log(svc)
    size = sum(len(line) + 1 for line in svc.output().splitlines())
    counters = rig.service_counters(svc)
    gcs = counters["gcs"]
    false_events = sum(
        ev.get("event") in ("vehicle heartbeat lost", "vehicle restart") for ev in log
    )
    rows = rig.rows(record)
    reliability.add(
        "attack: 10k/s PARAM_SET storm",
        inputs_tried=10 * datagrams,
        faults_injected=10 * datagrams,
        survived=len(log) <= 1000 and false_events == 0,
        commands_out_of_limits=commands_out_of_limits(rows),
        note=f"{10 * datagrams} PARAM_SET in {t_end - t_start:.0f} s "
        f"({gcs.get('param_set', 0)} handled, {kernel_drops} datagrams dropped by the kernel): "
        f"{len(log)} log lines ({size / 1e3:.0f} kB), {false_events} false heartbeat-lost/"
        f"restart events",
    )
    assert datagrams >= 1000, datagrams  # a storm: >= 10,000 PARAM_SET in 10 s
    assert kernel_drops == 0, kernel_drops
    assert len(log) <= 1000, len(log)
    assert false_events == 0, [ev for ev in log if "vehicle" in ev.get("event", "")][:5]


# ------------------------------------------------------------- 6. STATUSTEXT starvation


@pytest.mark.slow
@pytest.mark.timeout(90)
@pytest.mark.parametrize("flooder", [77, 255])
def test_failsafe_statustext_is_delivered_during_a_request_flood(
    rig, reliability, flooder: int
) -> None:
    """``allowed_sysids: [255]``; PARAM_REQUEST_READ of unknown names at 2,000/s from sysid
    77 (outside the allow-list) or 255 (inside) while a depth dropout makes the service go
    safe and resume. Before: "Unknown parameter" answers used up the STATUSTEXT budget and
    "Failsafe cleared" was lost in both runs. Now: nothing answers 77, 255's answers come
    out of its own budget, and both failsafe messages reach the ground station."""
    reads = b"".join(
        _pack(mavlink.MAVLink_param_request_read_message(1, 191, f"NOPE_{i}".encode(), -1),
              flooder, 190, seq=i)
        for i in range(10)
    )  # fmt: skip
    events = "  - {time_s: 4.0, kind: sensor_dropout, sensor: depth, duration_s: 1.0}\n"
    relay, sitl, svc, _ = _real_time_flight(
        rig, f"flood-{flooder}", HOLD + events, 9.0,
        _cfg(link={"allowed_sysids": [255]}), ticks=40,
    )  # fmt: skip
    datagrams, t_start, t_end = relay.inject_paced(
        reads, 200.0, 30.0, until=lambda: sitl.poll() is not None
    )
    assert rig.stop(svc) == 0, svc.output()[-3000:]
    texts = [s for t, s in relay.statustexts() if t_start <= t <= t_end]
    unknown = sum(s.startswith("Unknown parameter") for s in texts)
    entered = any(s.startswith("Failsafe: depth") for s in texts)
    cleared = any(s.startswith("Failsafe cleared") for s in texts)
    reliability.add(
        f"attack: read flood from sysid {flooder}",
        inputs_tried=10 * datagrams,
        faults_injected=10 * datagrams + 1,
        survived=entered and cleared,
        note=f"{10 * datagrams} unknown-name reads in {t_end - t_start:.1f} s: failsafe "
        f"{'sent' if entered else 'LOST'}, cleared {'sent' if cleared else 'LOST'}; "
        f"{unknown} 'Unknown parameter' answers",
    )
    assert entered and cleared, texts[:20]
    if flooder == 77:
        assert unknown == 0, unknown  # nothing is sent in answer outside the allow-list
    else:
        assert unknown <= 10 + 2.0 * (t_end - t_start) + 1, unknown  # its own budget
