"""The depth reference at start: pinned by the config, else the flight
controller's BARO2_GND_PRESS / BARO_SPEC_GRAV, else a surface calibration (N readings
at the surface averaged, as ArduSub does at boot) once the flight controller has not
answered. Until one is known there is no depth, so the tick stays in failsafe."""

from __future__ import annotations

import asyncio
import math

import pytest

from autopilot.clock import Tick
from autopilot.link import mavlink
from autopilot.output import Sent
from autopilot.vehicle_params import (
    DepthReference,
    SurfaceCalibration,
    is_baro_calibration,
    resolve_reference,
)
from auv_common.pressure import depth_to_press_hpa


def test_calibration_averages_n_readings_that_agree() -> None:
    cal = SurfaceCalibration(4, spread_pa=500.0, lo_pa=80000.0, hi_pa=120000.0)
    got = [cal.feed(p) for p in (99000.0, 99100.0, 98900.0, 99200.0)]
    assert got[:3] == [None, None, None]
    assert got[3] == pytest.approx(99050.0)
    assert cal.feed(50000.0) == pytest.approx(99050.0)  # done: later readings change nothing


def test_calibration_starts_again_when_the_vehicle_is_not_still_or_a_reading_is_bad() -> None:
    cal = SurfaceCalibration(3, spread_pa=500.0, lo_pa=80000.0, hi_pa=120000.0)
    for p in (99000.0, 99100.0, 104000.0):  # a wave / the vehicle moving: 5 kPa apart
        assert cal.feed(p) is None
    assert cal.restarts == 1
    assert cal.feed(math.nan) is None and cal.feed(130000.0) is None  # not a surface pressure
    assert cal.restarts == 2
    assert [cal.feed(p) for p in (101000.0, 101010.0, 101020.0)][-1] == pytest.approx(101010.0)


def test_pinned_values_win_then_the_flight_controller_then_the_calibration() -> None:
    fc = DepthReference(102968.0, 1.024, "BARO2_GND_PRESS")
    assert resolve_reference(None, None, None) is None  # nothing known yet: wait
    assert resolve_reference(None, None, None, calibrated_pa=99000.0) is None  # FC may answer
    ref = resolve_reference(None, None, fc, calibrated_pa=99000.0, fc_silent=True)
    assert (ref.surface_pa, ref.spec_grav) == (102968.0, 1.024)
    ref = resolve_reference(101325.0, None, fc)
    assert (ref.surface_pa, ref.spec_grav) == (101325.0, 1.024)
    assert "config surface_pa" in ref.source and "BARO_SPEC_GRAV" in ref.source
    ref = resolve_reference(None, None, None, calibrated_pa=99000.0, fc_silent=True)
    assert (ref.surface_pa, ref.spec_grav) == (99000.0, 1.0)  # ArduSub's default density
    assert resolve_reference(None, 1.02, None, fc_silent=True) is None  # calibration pending


def test_arducopter_style_calibration_reports_are_recognised(make_decoded) -> None:
    text = mavlink.MAVLink_statustext_message(6, b"Barometer calibration complete")
    ack = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0)
    other = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_SET_SERVO, 0)
    assert is_baro_calibration(make_decoded(text)) and is_baro_calibration(make_decoded(ack))
    assert not is_baro_calibration(make_decoded(other))


def test_ardusub_per_sensor_calibration_reports_are_recognised(make_decoded) -> None:
    """ArduSub 4.7 reports each barometer at boot ("Barometer 2 calibration complete")."""
    for text in (b"Barometer 1 calibration complete", b"Barometer 2 calibration complete"):
        assert is_baro_calibration(make_decoded(mavlink.MAVLink_statustext_message(6, text)))
    for text in (b"Calibrating barometer", b"Barometer 2 calibration failed"):
        assert not is_baro_calibration(make_decoded(mavlink.MAVLink_statustext_message(6, text)))


class _Wire:
    """Stands in for the elevator output (no vehicle to send to here)."""

    form = "servo"
    limit_rad = math.radians(20)

    def command(self, angle_rad: float) -> Sent:
        return Sent(angle_rad, 1500.0)


def _frame(svc, make_decoded, ms: int, press_hpa: float) -> Tick:
    for msg in (
        mavlink.MAVLink_attitude_message(ms, 0, 0.01 + 1e-5 * ms, 0, 0, 0.001 * ms, 0),
        mavlink.MAVLink_scaled_pressure2_message(ms, press_hpa + 1e-4 * ms, 0, 2000),
        mavlink.MAVLink_system_time_message(0, ms),
    ):
        svc.dispatch(make_decoded(msg), ms / 1000.0)
    return Tick(ms // 50, ms / 1000.0, 0.05, 0.0, vehicle_ms=ms)


def test_silent_flight_controller_gets_a_surface_calibration_and_no_depth_before(
    make_config, tiny, make_decoded
) -> None:
    from autopilot.service import Service

    cfg = make_config(
        9, clock="vehicle", target_depth_m=5.0,
        telemetry={"surface_pa": None, "spec_grav": None, "fc_params_timeout_s": 0.1,
                   "fc_params_attempts": 2, "surface_cal_samples": 5},
    )  # fmt: skip
    svc = Service(cfg, controller_factory=lambda c, n: tiny(cfg=c, name=n))
    svc.pilot.output = _Wire()
    texts: list[str] = []
    svc.gcs.statustext = lambda sev, text: texts.append(text)  # type: ignore[method-assign]
    assert svc.telemetry.depth_ref is None

    async def ask_nobody() -> None:  # the vehicle is found, no PARAM_VALUE ever comes
        svc.depth_ref.vehicle_seen.set()
        task = asyncio.create_task(svc.depth_ref.run())
        await asyncio.sleep(0.5)  # 2 attempts x 0.1 s, then the fallback
        task.cancel()

    surface_hpa = 990.00  # 99,000 Pa at the surface
    svc.tick(_frame(svc, make_decoded, 0, surface_hpa))
    assert svc.mode == "failsafe" and "depth" in svc.failsafe.reason  # no depth yet
    asyncio.run(ask_nobody())
    assert "No BARO2_GND_PRESS: surface calibration" in texts
    for k in range(1, 8):
        svc.tick(_frame(svc, make_decoded, 50 * k, surface_hpa))
    ref = svc.telemetry.depth_ref
    assert ref is not None and ref.source == "surface calibration, default spec_grav"
    assert ref.surface_pa == pytest.approx(99000.0, abs=5.0)  # the readings drift 0.1 Pa/tick
    assert svc.mode == "control"
    assert abs(svc.telemetry.depth.value) < 0.01  # depth 0 at the surface it calibrated on
    assert any(t.startswith("Depth ref 9900") and "SG 1.000" in t for t in texts), texts
    # once calibrated, 0.4 m down reads 0.4 m
    svc.tick(_frame(svc, make_decoded, 450, depth_to_press_hpa(0.4, ref.surface_pa, 1.0)))
    assert svc.telemetry.depth.value == pytest.approx(0.4, abs=0.01)


def test_a_large_reference_change_at_depth_is_held_and_applied_at_the_surface(
    make_config, tiny, make_decoded
) -> None:
    from autopilot.service import Service

    cfg = make_config(9, clock="vehicle", target_depth_m=5.0,
                      telemetry={"surface_pa": None, "spec_grav": None})  # fmt: skip
    svc = Service(cfg, controller_factory=lambda c, n: tiny(cfg=c, name=n))
    svc.pilot.output = _Wire()
    texts: list[str] = []
    svc.gcs.statustext = lambda sev, text: texts.append(text)  # type: ignore[method-assign]

    def broadcast(name: str, value: float) -> None:
        msg = mavlink.MAVLink_param_value_message(
            name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 40, 1
        )
        svc.dispatch(make_decoded(msg), 0.0)

    keeper = svc.depth_ref
    keeper._fc_depth, keeper._fc_silent = DepthReference(102000.0, 1.0, "BARO2_GND_PRESS"), False
    svc.depth_ref.fc_params.on_message(make_decoded(mavlink.MAVLink_param_value_message(
        b"BARO_SPEC_GRAV", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 40, 0)))  # fmt: skip
    svc.depth_ref.apply()
    at_10m = depth_to_press_hpa(10.0, 102000.0, 1.0)
    svc.tick(_frame(svc, make_decoded, 0, at_10m))
    broadcast("BARO2_GND_PRESS", 90000.0)  # plausible, but 1.22 m at any depth
    assert svc.telemetry.depth_ref.surface_pa == 102000.0  # held
    assert texts[-1] == "Depth ref 90000 Pa SG 1.000 held until surface: moves depth 1.22 m > 0.5 m"
    svc.tick(_frame(svc, make_decoded, 50, at_10m))
    assert svc.telemetry.depth.value == pytest.approx(10.0, abs=0.01)
    # at the surface (0.2 m, with the reference in force) it is applied, with a WARNING
    for k in range(2, 6):  # the spike gate takes the step on its third reading
        svc.tick(_frame(svc, make_decoded, 50 * k, depth_to_press_hpa(0.2, 102000.0, 1.0)))
    assert svc.telemetry.depth_ref.surface_pa == 90000.0
    assert texts[-1].startswith("Depth ref 90000 Pa SG 1.000 (BARO2_GND_PRESS") and (
        "depth moved 1.22 m" in texts[-1]
    ), texts
    # an implausible one is refused outright, the last good kept
    broadcast("BARO_SPEC_GRAV", 2.0)
    assert svc.telemetry.depth_ref.spec_grav == 1.0
    assert texts[-1] == "BARO_SPEC_GRAV 2 refused: outside [0.9, 1.1]"
