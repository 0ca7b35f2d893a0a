"""Telemetry decoding of each depth source, source filtering, reboot detection, requests."""

from __future__ import annotations

import math

import pytest

from autopilot.config import TelemetryConfig
from autopilot.link import mavlink
from autopilot.telemetry import Telemetry
from auv_common.pressure import depth_to_press_hpa
from auv_common.pwm import PwmMap


def test_depth_from_each_source(make_decoded) -> None:
    sp = Telemetry(TelemetryConfig(spec_grav=1.024), PwmMap(), 1, 1)
    p = depth_to_press_hpa(12.0, 101325.0, 1.024)
    sp.handle(make_decoded(mavlink.MAVLink_scaled_pressure2_message(10, p, 0, 0)), 0.0)
    assert sp.depth.value == pytest.approx(12.0, abs=1e-3) and sp.depth.vehicle_ms == 10
    hud = Telemetry(TelemetryConfig(depth_source="vfr_hud"), PwmMap(), 1, 1)
    hud.handle(make_decoded(mavlink.MAVLink_vfr_hud_message(0, 1.4, 0, 0, -3.5, 0)), 0.0)
    assert hud.depth.value == 3.5
    gpi = Telemetry(TelemetryConfig(depth_source="global_position_int"), PwmMap(), 1, 1)
    gpi.handle(
        make_decoded(mavlink.MAVLink_global_position_int_message(5, 0, 0, 0, -7250, 0, 0, 0, 0)),
        0.0,
    )
    assert gpi.depth.value == pytest.approx(7.25)


def test_messages_from_other_systems_are_ignored(make_decoded) -> None:
    t = Telemetry(TelemetryConfig(), PwmMap(), 1, 1)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(1, 0, 0.3, 0, 0, 0, 0), 2, 1), 0.0)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(1, 0, 0.3, 0, 0, 0, 0), 1, 191), 0.0)
    assert t.pitch is None


def test_a_bad_reading_replaces_the_good_one_at_once(make_decoded) -> None:
    t = Telemetry(TelemetryConfig(), PwmMap(), 1, 1)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(1, 0, 0.1, 0, 0, 0, 0)), 0.0)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(2, 0, math.nan, 0, 0, 0, 0)), 0.0)
    assert not t.pitch.valid and t.pitch.reason == "non-finite"
    assert t.rejected["non_finite"] == 1


def test_reboot_is_detected_from_time_going_back_and_heartbeat_return(make_decoded) -> None:
    why: list[str] = []
    t = Telemetry(TelemetryConfig(heartbeat_loss_s=3.0), PwmMap(), 1, 1, on_restart=why.append)
    hb = mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)
    t.handle(make_decoded(hb), 0.0)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(60_000, 0, 0, 0, 0, 0, 0)), 0.0)
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(60_050, 0, 0, 0, 0, 0, 0)), 0.0)
    assert why == []
    # a second later (the vehicle was silent while it rebooted), its time starts again
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(300, 0, 0, 0, 0, 0, 0)), 1.0)
    assert why == []  # held: a time going back is a restart once the next one continues it
    t.handle(make_decoded(mavlink.MAVLink_attitude_message(320, 0, 0, 0, 0, 0, 0)), 1.02)
    assert len(why) == 1 and "back" in why[0] and t.rejected["vehicle_restart"] == 1
    assert not t.check_heartbeat(2.0)
    assert t.check_heartbeat(3.5)  # lost
    t.handle(make_decoded(hb), 10.0)
    assert len(why) == 2 and "heartbeat" in why[1]


@pytest.mark.parametrize("vehicle_clock", [False, True])
def test_a_replayed_older_time_or_a_time_flip_flop_is_no_restart(
    make_decoded, vehicle_clock: bool
) -> None:
    """The vehicle's time (ATTITUDE in real time, the SYSTEM_TIME frames with the vehicle
    clock): an older message replayed after each genuine one, and a forged time flipping
    between 4e9 and 0 ms, never make a timeline of their own: no restart, no rates renewed.
    A genuine restart still is one, on its second message (the lockstep clock's frame)."""
    why: list[str] = []
    t = Telemetry(
        TelemetryConfig(), PwmMap(), 1, 1, on_restart=why.append, vehicle_clock=vehicle_clock
    )

    def send(ms: int, t_rx: float) -> None:
        if vehicle_clock:
            msg = mavlink.MAVLink_system_time_message(0, ms)
        else:
            msg = mavlink.MAVLink_attitude_message(ms, 0, 0, 0, 0, 0, 0)
        t.handle(make_decoded(msg), t_rx)

    step = 50 if vehicle_clock else 20
    for k in range(100):  # arrivals in real time
        send(10_000 + step * k, step * k / 1000)
        send(9_000 + step * k, step * k / 1000)  # a message a second old, after each genuine
        send(9_000 + step * (k + 1), step * k / 1000)  # ... and its successor
    for _ in range(100):
        send(4_000_000_000, 5.0)
        send(0, 5.0)
    send(10_000 + step * 100, 5.0)  # the vehicle's own next time: drops the held ones
    assert why == [] and t.rejected["vehicle_restart"] == 0
    send(40, 8.0)  # the new boot's first time, after a silence: held
    assert why == []
    send(40 + step, 8.0 + step / 1000)  # continues it: a restart
    assert len(why) == 1 and t.boot == 1


def test_requests_cover_what_the_tick_needs() -> None:
    t = Telemetry(TelemetryConfig(attitude_hz=50, depth_hz=25), PwmMap(), 1, 1)
    reqs = {r.name: r.interval_us for r in t.requests(20.0, vehicle_clock=True)}
    assert reqs == {
        "ATTITUDE": 20_000,
        "SCALED_PRESSURE2": 40_000,
        "SERVO_OUTPUT_RAW": 20_000,
        "SYSTEM_TIME": 50_000,
    }
    assert "SYSTEM_TIME" not in {r.name for r in t.requests(20.0, vehicle_clock=False)}
