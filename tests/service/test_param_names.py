"""The MAVLink parameter names are a published interface: a ground station's saved parameter
file refers to them. The whole table (name, key, unit and bounds on the wire, in order) is
pinned here, so renaming a Python field cannot rename a parameter, and a new live setting
gets a declared name (``param(..., mavlink=...)``) and a line below."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.config import ServiceConfig, load
from autopilot.gcs import build_params
from auv_common.settings import param, section

# (MAVLink name, key, unit on the wire, min, max): bounds as a GCS sees them (angles in
# degrees, enums and booleans as their index range).
NAME_TABLE = [
    ("AP_CONTROLLER", "controller", "", 0.0, 3.0),
    ("AP_TARGET_M", "target_depth_m", "m", 0.0, 50.0),
    ("FS_STALE", "failsafe.stale_s", "s", 0.01, 10.0),
    ("FS_MAX_DEPTH", "failsafe.max_depth_m", "m", 0.5, 6000.0),
    ("FS_MAX_PITCH", "failsafe.max_pitch_rad", "deg", 5.0, 89.0),
    ("FS_SAFE_MODE", "failsafe.safe_mode", "", 0.0, 1.0),
    ("FS_NOSE_UP", "failsafe.nose_up_rad", "deg", 0.0, 20.0),
    ("FS_RESUME_TICKS", "failsafe.resume_ticks", "", 1.0, 1000.0),
    ("GCS_STATUS", "gcs.status_hz", "Hz", 0.0, 50.0),
    ("AUTH_ACTION", "authority.action", "", 0.0, 1.0),
    ("AUTH_RETRY", "authority.retry_s", "s", 0.1, 60.0),
    ("AUTH_ATTEMPTS", "authority.attempts", "", 1.0, 20.0),
    ("VEH_IYY", "control.vehicle.iyy_kgm2", "kg m^2", 0.01, 1000000.0),
    ("VEH_M_QDOT", "control.vehicle.m_qdot_kgm2", "kg m^2/rad", -1000000.0, 0.0),
    ("VEH_M_UQ", "control.vehicle.m_uq_kgm", "kg m/rad", -1000000.0, 1000000.0),
    ("VEH_M_UU_DELTA", "control.vehicle.m_uu_delta_kg", "kg/rad", -1000000.0, -1e-06),
    ("VEH_WEIGHT", "control.vehicle.weight_n", "N", 1.0, 1000000.0),
    ("VEH_ZG", "control.vehicle.zg_m", "m", 0.0, 1.0),
    ("VEH_NOM_SPEED", "control.vehicle.nominal_speed_mps", "m/s", 0.1, 5.0),
    ("VEH_MIN_SPEED", "control.vehicle.min_speed_mps", "m/s", 0.05, 5.0),
    ("VEH_MAX_SPEED", "control.vehicle.max_speed_mps", "m/s", 0.1, 10.0),
    ("ID_MEMORY", "control.identifier.memory_s", "s", 0.2, 3600.0),
    ("ID_DEAD_ZONE", "control.identifier.dead_zone_radps", "rad/s", 0.0, 1.0),
    ("ID_P0", "control.identifier.p0", "1", 1e-09, 1000.0),
    ("ID_TRACE_MAX", "control.identifier.trace_max", "1", 1e-09, 1000000.0),
    ("ID_BETA_MIN", "control.identifier.beta_min_radps2", "rad/s^2/rad", 1e-06, 100.0),
    ("ID_ALPHA_ABS_MAX", "control.identifier.alpha_abs_max_per_s2", "1/s^2", 0.1, 10000.0),
    ("ID_LAW_B_FLO_FRA", "control.identifier.law_b_floor_fraction", "1", 0.0, 1.0),
    ("ID_FIN_TAU", "control.identifier.fin_tau_s", "s", 0.0, 2.0),
    ("ID_ESTIMATE_BIAS", "control.identifier.estimate_bias", "", 0.0, 1.0),
    ("ID_HEAVE_REGRESS", "control.identifier.heave_regressor", "", 0.0, 1.0),
    ("ID_HEAVE_BW", "control.identifier.heave_bandwidth_radps", "rad/s", 0.01, 100.0),
    ("ID_HEALTH_WINDOW", "control.identifier.health_window_s", "s", 0.0, 60.0),
    ("ID_FALLBAC_RATIO", "control.identifier.fallback_ratio", "1", 1.0, 1000.0),
    ("ID_FALLBAC_AFTER", "control.identifier.fallback_after_s", "s", 0.0, 60.0),
    ("ID_REENGAG_RATIO", "control.identifier.reengage_ratio", "1", 0.1, 1000.0),
    ("ID_REENGAG_AFTER", "control.identifier.reengage_after_s", "s", 0.0, 600.0),
    ("ID_RESTAR_CORREL", "control.identifier.restart_correlation", "1", 0.0, 1.0),
    ("ID_RESTAR_WINDOW", "control.identifier.restart_window_s", "s", 0.1, 60.0),
    ("ID_RESTART_AFTER", "control.identifier.restart_after_s", "s", 0.0, 60.0),
    ("ID_RESTART_P", "control.identifier.restart_p", "1", 1e-09, 1000.0),
    ("SURF_DESIGN", "control.surface.design", "", 0.0, 1.0),
    ("SURF_POLE1", "control.surface.sliding_poles_per_s", "1/s", -20.0, -0.01),
    ("SURF_POLE2", "control.surface.sliding_poles_per_s", "1/s", -20.0, -0.01),
    ("SURF_POLE3", "control.surface.sliding_poles_per_s", "1/s", -20.0, -0.01),
    ("SURF_INTEGRAL", "control.surface.integral", "", 0.0, 1.0),
    ("SURF_INT_LIM", "control.surface.integral_limit_ms", "m s", 0.0, 10000.0),
    ("SURF_PIT_DEM_LIM", "control.surface.pitch_demand_limit", "", 0.0, 1.0),
    ("SURF_AUTHORI_REF", "control.surface.authority_reference_rad", "deg", 0.0, 45.0),
    ("SURF_INT_ZONE", "control.surface.integral_zone_m", "m", 0.0, 1000.0),
    ("SURF_IN_MA_RE_PI", "control.surface.integral_max_ref_pitch_rate_radps", "rad/s", 0.0, 10.0),
    ("LAW_SW_GAIN", "control.law.switching_gain_radps", "rad/s", 1e-06, 10.0),
    ("LAW_BND_LAYER", "control.law.boundary_layer_radps", "rad/s", 1e-06, 10.0),
    ("LAW_GAIN_REF", "control.law.gain_reference_hz", "Hz", 0.0, 1000.0),
    ("LAW_ELEV_LIM", "control.law.elevator_limit_rad", "deg", 5.0, 45.0),
    ("LAW_SAFE_ELEV", "control.law.safe_elevator_rad", "deg", -45.0, 45.0),
    ("GOV_THETA_MAX", "control.governor.theta_max_rad", "deg", 1.0, 60.0),
    ("GOV_PIT_RATE_MAX", "control.governor.pitch_rate_max_radps", "rad/s", 0.01, 2.0),
    ("GOV_PIT_ACC_MAX", "control.governor.pitch_accel_max_radps2", "rad/s^2", 0.05, 10.0),
    ("GOV_PIT_BW", "control.governor.pitch_bandwidth_radps", "rad/s", 0.1, 20.0),
    ("GOV_FIN_AUT_FRAC", "control.governor.fin_authority_fraction", "1", 0.0, 1.0),
    ("GOV_HOL_AUT_FRAC", "control.governor.hold_authority_fraction", "1", 0.0, 1.0),
    ("GOV_TRACK_FEEDBA", "control.governor.tracking_feedback_per_s", "1/s", 0.0, 10.0),
    ("GOV_TRACK_MARGIN", "control.governor.tracking_margin_rad", "deg", 0.0, 20.0),
    ("GOV_DEP_T_C", "control.governor.depth_time_constant_s", "s", 0.1, 100.0),
    ("GOV_SINE_KINEMAT", "control.governor.sine_kinematics", "", 0.0, 1.0),
    ("GOV_BRA_PIT_RATE", "control.governor.braking_pitch_rate_radps", "rad/s", 0.01, 2.0),
    ("GOV_DR_IN_RA_LIM", "control.governor.drift_in_rate_limit", "", 0.0, 1.0),
    ("GOV_BRA_SPE_EXPO", "control.governor.braking_speed_exponent", "1", 0.0, 3.0),
    ("GOV_BRA_REF_SPEE", "control.governor.braking_reference_speed_mps", "m/s", 0.1, 10.0),
    ("GOV_BRAKIN_HEAVE", "control.governor.braking_heave_m_per_radian", "m/rad", 0.0, 5.0),
    ("GOV_LEASH", "control.governor.leash_m", "m", 0.0, 100.0),
    ("OBSE_ENABLED", "control.observer.enabled", "", 0.0, 1.0),
    ("OBSE_BANDWIDTH", "control.observer.bandwidth_radps", "rad/s", 0.01, 20.0),
    ("OBSE_BIAS_BW", "control.observer.bias_bandwidth_radps", "rad/s", 0.0, 20.0),
    ("OBSE_FEEDFORWARD", "control.observer.feedforward", "", 0.0, 1.0),
    ("OBSE_BIAS_LIMIT", "control.observer.bias_limit_mps", "m/s", 0.0, 5.0),
    ("OBSE_JUMP_GATE", "control.observer.jump_gate_m", "m", 0.0, 100.0),
    ("OBSE_CRUI_DRIF_T", "control.observer.cruise_drift_time_s", "s", 0.0, 100.0),
    ("OBSE_PIT_ENABLED", "control.observer.pitch_enabled", "", 0.0, 1.0),
    ("OBSE_PIT_RATE_BW", "control.observer.pitch_rate_bandwidth_radps", "rad/s", 0.1, 200.0),
    ("OBSE_PI_RA_BI_BW", "control.observer.pitch_rate_bias_bandwidth_radps", "rad/s", 0.0, 20.0),
    ("OBSE_PIT_BW", "control.observer.pitch_bandwidth_radps", "rad/s", 0.01, 200.0),
    ("SMCO_ENABLED", "control.smc_observer.enabled", "", 0.0, 1.0),
    ("SMCO_BANDWIDTH", "control.smc_observer.bandwidth_radps", "rad/s", 0.01, 20.0),
    ("SMCO_BIAS_BW", "control.smc_observer.bias_bandwidth_radps", "rad/s", 0.0, 20.0),
    ("SMCO_FEEDFORWARD", "control.smc_observer.feedforward", "", 0.0, 1.0),
    ("SMCO_BIAS_LIMIT", "control.smc_observer.bias_limit_mps", "m/s", 0.0, 5.0),
    ("SMCO_JUMP_GATE", "control.smc_observer.jump_gate_m", "m", 0.0, 100.0),
    ("SMCO_CRUI_DRIF_T", "control.smc_observer.cruise_drift_time_s", "s", 0.0, 100.0),
    ("SMCO_PIT_ENABLED", "control.smc_observer.pitch_enabled", "", 0.0, 1.0),
    ("SMCO_PIT_RATE_BW", "control.smc_observer.pitch_rate_bandwidth_radps", "rad/s", 0.1, 200.0),
    ("SMCO_PI_RA_BI_BW", "control.smc_observer.pitch_rate_bias_bandwidth_radps", "rad/s",
     0.0, 20.0),
    ("SMCO_PIT_BW", "control.smc_observer.pitch_bandwidth_radps", "rad/s", 0.01, 200.0),
    ("PID_DEPTH_KP", "control.pid.depth_kp_radpm", "rad/m", 0.0, 10.0),
    ("PID_DEPTH_KI", "control.pid.depth_ki_radpms", "rad/(m s)", 0.0, 10.0),
    ("PID_DEPTH_KD", "control.pid.depth_kd_radspm", "rad s/m", 0.0, 10.0),
    ("PID_DEP_INT_LIM", "control.pid.depth_integral_limit_rad", "deg", 0.0, 57.2958),
    ("PID_DEP_INT_ZONE", "control.pid.depth_integral_zone_m", "m", 0.0, 1000.0),
    ("PID_PITCH_MAX", "control.pid.pitch_max_rad", "deg", 1.0, 60.0),
    ("PID_PITCH_KP", "control.pid.pitch_kp", "rad/rad", 0.0, 50.0),
    ("PID_PITCH_KI", "control.pid.pitch_ki_per_s", "1/s", 0.0, 50.0),
    ("PID_PITCH_KD", "control.pid.pitch_kd_s", "s", 0.0, 50.0),
    ("PID_PIT_INT_LIM", "control.pid.pitch_integral_limit_rad", "deg", 0.0, 57.2958),
    ("PID_REFERENCE", "control.pid.reference", "", 0.0, 1.0),
    ("PID_GAINS", "control.pid.gains", "", 0.0, 1.0),
    ("PID_PIT_BW", "control.pid.pitch_bandwidth_radps", "rad/s", 0.05, 20.0),
    ("PID_DEP_BW", "control.pid.depth_bandwidth_radps", "rad/s", 0.01, 10.0),
    ("PID_FEEDFORWARD", "control.pid.feedforward", "", 0.0, 1.0),
    ("AUTH_ENABLED", "control.authority.enabled", "", 0.0, 1.0),
    ("AUTH_RESPO_MEMOR", "control.authority.response_memory_s", "s", 0.1, 30.0),
    ("AUTH_RESPO_HORIZ", "control.authority.response_horizon_s", "s", 0.0, 2.0),
    ("AUTH_MODEL_MEMOR", "control.authority.model_memory_s", "s", 0.0, 3600.0),
    ("AUTH_RESPO_NOISE", "control.authority.response_noise_radps", "rad/s", 1e-05, 1.0),
    ("AUTH_CONFI_SIGMA", "control.authority.confidence_sigmas", "1", 0.0, 10.0),
    ("AUTH_MAX_STD", "control.authority.max_std", "1", 0.01, 10.0),
    ("AUTH_LOST_EFFECT", "control.authority.lost_effectiveness", "1", 0.0, 1.0),
    ("AUTH_LOST_S_MIN", "control.authority.lost_s_min_radps", "rad/s", 0.0, 10.0),
    ("AUTH_LOST_HOLD", "control.authority.lost_hold_s", "s", 0.0, 30.0),
    ("AUTH_SATURA_LOST", "control.authority.saturation_lost_s", "s", 0.0, 60.0),
    ("AUTH_MIN_PIT_AUT", "control.authority.min_pitch_authority_rad", "deg", 0.0, 85.9437),
    ("AUTH_STOP_RESPON", "control.authority.stop_response_s", "s", 0.0, 60.0),
    ("AUTH_STO_PIT_TOL", "control.authority.stop_pitch_tolerance_rad", "deg", 0.0, 28.6479),
    ("AUTH_STO_RAT_TOL", "control.authority.stop_rate_tolerance_radps", "rad/s", 0.0, 1.0),
    ("AUTH_STO_HOL_FRA", "control.authority.stop_hold_fraction", "1", 0.0, 1.0),
    ("AUTH_DEGRA_EFFEC", "control.authority.degraded_effectiveness", "1", 0.0, 1.0),
    ("AUTH_DEGRAD_HOLD", "control.authority.degraded_hold_s", "s", 0.0, 600.0),
    ("AUTH_DEG_EXI_EFF", "control.authority.degraded_exit_effectiveness", "1", 0.0, 1.0),
    ("AUTH_CON_VAR_FRA", "control.authority.confident_variance_fraction", "1", 0.0, 1.0),
    ("AUTH_SCALE_MIN", "control.authority.scale_min", "1", 0.01, 1.0),
    ("AUTH_RESCALE_LAW", "control.authority.rescale_law", "", 0.0, 1.0),
    ("AP_GAINS", "control.gains", "", 0.0, 1.0),
]  # fmt: skip


def _wire_bounds(d) -> tuple[float | None, float | None]:
    if d.choices is not None:
        return 0.0, float(len(d.choices) - 1)
    if d.kind is bool:
        return 0.0, 1.0
    return d.lo, d.hi


def _same(a: float | None, b: float | None) -> bool:
    return (a is None and b is None) or (
        a is not None and b is not None and math.isclose(a, b, rel_tol=1e-5, abs_tol=1e-12)
    )


def test_the_whole_parameter_name_table_is_pinned() -> None:
    table = build_params(load(None))
    got = [(d.name, d.key, d.unit) for d in table]
    assert got == [row[:3] for row in NAME_TABLE]
    for d, (name, _key, _unit, lo, hi) in zip(table, NAME_TABLE, strict=True):
        wire_lo, wire_hi = _wire_bounds(d)
        assert _same(wire_lo, lo) and _same(wire_hi, hi), (name, wire_lo, wire_hi, lo, hi)


def test_tuple_elements_are_named_by_their_declared_pattern() -> None:
    cfg = load(None)
    two = dataclasses.replace(
        cfg,
        control=dataclasses.replace(
            cfg.control,
            surface=dataclasses.replace(
                cfg.control.surface, integral=False, sliding_poles_per_s=(-1.5, -1.0)
            ),
        ),
    )
    names = [d.name for d in build_params(two) if d.key == "control.surface.sliding_poles_per_s"]
    assert names == ["SURF_POLE1", "SURF_POLE2"]


@dataclasses.dataclass(frozen=True)
class _NewSection:
    gain: float = param(1.0, lo=0.0, hi=2.0, live=True, mavlink="GAIN")
    forgotten_s: float = param(1.0, lo=0.0, hi=2.0, live=True)


@dataclasses.dataclass(frozen=True)
class _StatusSection:
    status_hz: float = param(1.0, lo=0.0, hi=2.0, live=True, mavlink="STATUS")


@dataclasses.dataclass(frozen=True)
class _WithUnnamed(ServiceConfig):
    extra: _NewSection = section(_NewSection, mavlink="NEW")


@dataclasses.dataclass(frozen=True)
class _WithDuplicate(ServiceConfig):
    extra: _StatusSection = section(_StatusSection, mavlink="GCS")


@dataclasses.dataclass(frozen=True)
class _WithLong(ServiceConfig):
    extra: _StatusSection = section(_StatusSection, mavlink="GCS_SECONDARY")


def test_a_live_setting_without_a_declared_name_stops_the_table_naming_it() -> None:
    with pytest.raises(ValueError, match=r"without a MAVLink name.*: extra\.forgotten_s$"):
        build_params(_WithUnnamed())


def test_a_duplicate_or_overlong_name_stops_the_table_naming_it() -> None:
    with pytest.raises(ValueError, match=r"extra\.status_hz: parameter name 'GCS_STATUS'"):
        build_params(_WithDuplicate())
    with pytest.raises(ValueError, match=r"extra\.status_hz: .*'GCS_SECONDARY_STATUS' too long"):
        build_params(_WithLong())
