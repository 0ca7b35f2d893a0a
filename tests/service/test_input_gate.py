"""The plausibility gate's parts, in process: flight-controller values against their
declared bounds, the last good value kept, the depth shift of a new reference, the speed
gate and the fin's useful speed, a REAL32 PARAM_SET at a bound."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest

from autopilot import config as config_mod
from autopilot.config import TelemetryConfig
from autopilot.failsafe import Failsafe
from autopilot.gcs import build_params
from autopilot.link import mavlink
from autopilot.telemetry import Telemetry
from autopilot.vehicle_params import (
    DepthReference,
    ParamClient,
    check_fc_param,
    reference_shift_m,
    servo_mismatches,
    servo_params,
)
from auv_common.pwm import PwmMap

REAL32, INT16, INT32 = (
    mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT32,
)  # fmt: skip


@pytest.mark.parametrize(
    ("name", "value", "ptype", "said"),
    [
        ("BARO_SPEC_GRAV", 2.0, REAL32, "BARO_SPEC_GRAV 2 refused: outside [0.9, 1.1]"),
        ("BARO_SPEC_GRAV", 1.0, INT32, "BARO_SPEC_GRAV 1 refused: param_type INT32 (REAL32"),
        ("BARO2_GND_PRESS", 1.0, REAL32, "BARO2_GND_PRESS 1 refused: outside [80000, 120000] Pa"),
        ("BARO1_GND_PRESS", math.nan, REAL32, "BARO1_GND_PRESS nan refused: not finite"),
        ("SERVO9_MAX", math.inf, INT16, "SERVO9_MAX inf refused: not finite"),
        ("SERVO9_MIN", 1500.5, REAL32, "SERVO9_MIN 1500.5 refused: not an integer"),
        ("SERVO9_TRIM", 3000.0, INT16, "SERVO9_TRIM 3000 refused: outside [800, 2200] us"),
        ("SERVO9_REVERSED", 2.0, INT16, "SERVO9_REVERSED 2 refused: outside [0, 1]"),
    ],
)
def test_an_implausible_flight_controller_value_is_refused_naming_it_and_the_bound(
    name: str, value: float, ptype: int, said: str
) -> None:
    why = check_fc_param(name, value, ptype)
    assert why is not None and why.startswith(said), why


def test_plausible_values_pass_and_other_names_are_not_judged() -> None:
    assert check_fc_param("BARO_SPEC_GRAV", 1.025, REAL32) is None
    assert check_fc_param("BARO2_GND_PRESS", 97000.0, REAL32) is None
    assert check_fc_param("SERVO9_MIN", 1100.0, INT16) is None
    assert check_fc_param("SYSID_THISMAV", math.nan, INT16) is None  # not read for anything


def test_the_bounds_are_the_settings_own() -> None:
    lo, hi = config_mod.SPEC_GRAV_RANGE
    assert check_fc_param("BARO_SPEC_GRAV", lo, REAL32) is None
    assert check_fc_param("BARO_SPEC_GRAV", math.nextafter(hi, 2.0), REAL32) is not None
    with pytest.raises(Exception):  # noqa: B017 - the same bound refuses the pinned setting
        config_mod.from_mapping({"telemetry": {"spec_grav": math.nextafter(hi, 2.0)}})


class _Sent:
    def send(self, msg: object) -> None:
        pass


def _pv(name: str, value: float, ptype: int = REAL32) -> SimpleNamespace:
    return SimpleNamespace(
        get_type=lambda: "PARAM_VALUE", get_srcSystem=lambda: 1, get_srcComponent=lambda: 1,
        param_id=name, param_value=value, param_type=ptype,
    )  # fmt: skip


def test_a_refused_value_keeps_the_last_good_one_and_is_reported() -> None:
    said: list[tuple[str, str]] = []
    client = ParamClient(_Sent(), 1, 1, on_refused=lambda n, w: said.append((n, w)))
    assert client.on_message(_pv("BARO_SPEC_GRAV", 1.02)) == "BARO_SPEC_GRAV"
    assert client.on_message(_pv("BARO_SPEC_GRAV", 1e9)) is None
    assert client.values["BARO_SPEC_GRAV"].value == pytest.approx(1.02)
    assert said == [("BARO_SPEC_GRAV", "BARO_SPEC_GRAV 1e+09 refused: outside [0.9, 1.1]")]


def test_refused_servo_values_are_named_not_called_unreported() -> None:
    client = ParamClient(_Sent(), 1, 1)
    client.on_message(_pv("SERVO9_MAX", math.nan, INT16))
    for f, v in (("FUNCTION", 0), ("MIN", 1100), ("TRIM", 1500), ("REVERSED", 0)):
        client.on_message(_pv(f"SERVO9_{f}", v, INT16))
    sp = servo_params(client.values, 9, client.refused)
    assert sp.max_us is None and sp.min_us == 1100
    assert servo_mismatches(sp, PwmMap(), "servo") == ["SERVO9_MAX nan refused: not finite"]


def test_the_depth_shift_of_a_new_reference() -> None:
    old = DepthReference(102000.0, 1.0, "a")
    assert reference_shift_m(old, DepthReference(90000.0, 1.0, "b"), 10.0) == pytest.approx(
        12000.0 / 9800.0
    )
    # a specific gravity moves the depth in proportion to it: nothing at the surface
    assert reference_shift_m(old, DepthReference(102000.0, 1.02, "c"), 0.0) == 0.0
    assert reference_shift_m(old, DepthReference(102000.0, 1.02, "c"), 10.0) == pytest.approx(
        10.0 - 10.0 / 1.02
    )


def _hud(speed: float, ms: int, make_decoded) -> object:
    return make_decoded(mavlink.MAVLink_vfr_hud_message(speed, speed, 0, 0, -3.0, 0))


def _tel() -> Telemetry:
    return Telemetry(
        TelemetryConfig(speed_source="vfr_hud", depth_source="vfr_hud"), PwmMap(), 1, 1
    )


def _feed(t: Telemetry, speeds: list[float], make_decoded) -> list[bool]:
    out = []
    for k, v in enumerate(speeds):
        t.handle(make_decoded(mavlink.MAVLink_system_time_message(0, 50 * k)), 0.05 * k)
        t.handle(_hud(v, 50 * k, make_decoded), 0.05 * k)
        out.append(t.speed.valid)
    return out


def test_the_speed_gate_holds_jumps_and_accepts_a_confirmed_step(make_decoded) -> None:
    t = _tel()
    # a ramp the vehicle can make, then a step to 1.0 (accepted on its third reading)
    assert _feed(t, [1.5, 1.51, 1.52, 1.0, 1.0, 1.0, 1.0], make_decoded) == [
        True, True, True, False, False, True, True,
    ]  # fmt: skip
    assert t.rejected["speed_jump"] == 2 and t.rejected["speed_step_accepted"] == 1


def test_alternating_speed_readings_are_never_accepted(make_decoded) -> None:
    t = _tel()
    assert _feed(t, [1.5, *[0.0, 5.0] * 10], make_decoded)[1:] == [False] * 20
    assert "jump from 1.50 m/s" in t.speed.reason


def test_a_speed_below_the_fins_useful_speed_is_not_flown(make_decoded) -> None:
    cfg = config_mod.from_mapping({"telemetry": {"speed_source": "vfr_hud"}})
    fs = Failsafe(cfg.failsafe, cfg.telemetry, cfg.control.vehicle.min_speed_mps)
    t = Telemetry(cfg.telemetry, PwmMap(), 1, 1)

    def feed(speed: float) -> Any:
        for msg in (
            mavlink.MAVLink_attitude_message(0, 0.0, 0.01, 0.0, 0.0, 0.002, 0.0),
            mavlink.MAVLink_scaled_pressure2_message(0, 1113.25, 0.0, 1500),
            mavlink.MAVLink_vfr_hud_message(speed, speed, 0, 0, -1.0, 0),
        ):
            t.handle(make_decoded(msg), 0.0)
        return fs.assess(t, 0.0, None, False, 0.0)

    # slow from the first reading on (propeller off): flown (the authority monitor's turn)
    assert feed(0.2).meas.speed_mps == pytest.approx(0.2) and fs.speed_measured
    fs2 = Failsafe(cfg.failsafe, cfg.telemetry, cfg.control.vehicle.min_speed_mps)
    fs = fs2
    t = Telemetry(cfg.telemetry, PwmMap(), 1, 1)
    assert feed(1.5).meas.speed_mps == 1.5
    for _ in range(3):  # at speed, then a steady 0.2 (the step confirmed by the gate)
        a = feed(0.2)
    assert a.meas is not None and a.meas.speed_mps == 1.5 and not fs.speed_measured
    assert fs.speed_problem == "0.20 m/s below the fin's useful 0.30 m/s"


def test_a_real32_set_at_a_bound_is_the_declared_bound() -> None:
    (d,) = [p for p in build_params(config_mod.load(None)) if p.name == "GOV_PIT_RATE_MAX"]
    import struct

    wire = struct.unpack("<f", struct.pack("<f", 0.01))[0]  # 0.0099999998
    assert wire < 0.01 and d.from_wire(wire) == 0.01
    with pytest.raises(ValueError, match="below the minimum"):
        d.from_wire(0.0099)


def test_a_new_reference_is_cross_checked_with_the_flight_controllers_own_depth() -> None:
    from autopilot.vehicle_params import reference_disagrees

    old = DepthReference(102000.0, 1.0, "a")
    press_hpa = (102000.0 + 9800.0 * 10.0) / 100.0  # 10 m with the old reference
    lie = DepthReference(90000.0, 1.0, "b")
    why = reference_disagrees(old, lie, press_hpa, 10.0, 0.5)
    assert (
        why
        == "Depth ref 90000 Pa SG 1.000 refused: depth 11.22 m, the flight controller's own 10.00 m"
    )
    assert (
        reference_disagrees(old, DepthReference(102300.0, 1.0, "c"), press_hpa, 10.0, 0.5) is None
    )
    # the old one disagreed as much: no source to prefer, not refused
    assert reference_disagrees(old, lie, press_hpa, 12.0, 0.5) is None
