"""Typed, bounded configuration of the control core (the factory: :mod:`autopilot.control.factory`).

Every value is declared once with its default, bounds, unit and doc
(:func:`auv_common.settings.param`). The declared defaults ARE the tuned ones: a
service YAML nests this object under ``control:`` and only states what it changes.
The tick period ``T`` is never configured here: controllers receive ``dt_s`` each
step and rebuild their discrete model from it (20 Hz default, 10-50 Hz supported).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.authority import AuthorityConfig
from auv_common.settings import param, section

CONTROLLERS = ("asmc", "smc", "pid")


@dataclass(frozen=True)
class VehicleNominal:
    """REMUS 100 pitch-plane coefficients (Prestero 2001, design §5 table).

    They give the nominal continuous model of design §4, evaluated at the
    measured forward speed ``u0``:
    ``alpha_q = M_uq*u0/(Iyy - M_qdot)``, ``alpha_th = -W*zG/(Iyy - M_qdot)``,
    ``beta = M_uu_delta*u0^2/(Iyy - M_qdot)``. The fixed-parameter SMC uses these
    throughout; the adaptive SMC starts from them and falls back to them.
    """

    iyy_kgm2: float = param(
        3.45, mavlink="IYY", lo=0.01, hi=1e6, unit="kg m^2", doc="pitch inertia"
    )
    m_qdot_kgm2: float = param(
        -4.88,
        mavlink="M_QDOT",
        lo=-1e6,
        hi=0.0,
        unit="kg m^2/rad",
        doc="added pitch inertia M_qdot",
    )
    m_uq_kgm: float = param(
        -2.0, mavlink="M_UQ", lo=-1e6, hi=1e6, unit="kg m/rad", doc="pitch damping M_uq (times u0)"
    )
    m_uu_delta_kg: float = param(
        -6.15,
        mavlink="M_UU_DELTA",
        lo=-1e6,
        hi=-1e-6,
        unit="kg/rad",
        doc="fin moment M_uu_delta (times u0^2); < 0",
    )
    weight_n: float = param(299.0, mavlink="WEIGHT", lo=1.0, hi=1e6, unit="N", doc="weight W")
    zg_m: float = param(
        0.0196, mavlink="ZG", lo=0.0, hi=1.0, unit="m", doc="CG below CB (restoring arm)"
    )
    nominal_speed_mps: float = param(
        1.5,
        mavlink="NOM_SPEED",
        lo=0.1,
        hi=5.0,
        unit="m/s",
        doc="speed used when the measured speed is unusable",
    )
    min_speed_mps: float = param(
        0.3,
        mavlink="MIN_SPEED",
        lo=0.05,
        hi=5.0,
        unit="m/s",
        doc="floor on u0 in the model (depth needs speed)",
    )
    max_speed_mps: float = param(
        4.0, mavlink="MAX_SPEED", lo=0.1, hi=10.0, unit="m/s", doc="ceiling on u0 in the model"
    )


@dataclass(frozen=True)
class IdentifierConfig:
    """Recursive least squares with forgetting and dead zone (paper eqs. 25-29), guarded."""

    memory_s: float = param(
        5.0,
        mavlink="MEMORY",
        lo=0.2,
        hi=3600.0,
        unit="s",
        doc="forgetting memory; rho = exp(-T/memory_s) (paper rho=0.99 is 5 s at 20 Hz)",
    )
    dead_zone_radps: float = param(
        0.006,
        mavlink="DEAD_ZONE",
        lo=0.0,
        hi=1.0,
        unit="rad/s",
        doc="dead zone g on the pitch-rate prediction error (set above the noise floor)",
    )
    p0: float = param(
        0.1, mavlink="P0", lo=1e-9, hi=1e3, unit="1", doc="initial covariance P = p0*I"
    )
    trace_max: float = param(
        10.0,
        mavlink="TRACE_MAX",
        lo=1e-9,
        hi=1e6,
        unit="1",
        doc="bound on trace(P) (no excitation winds P up)",
    )
    beta_min_radps2: float = param(
        0.2,
        mavlink="BETA_MIN",
        lo=1e-6,
        hi=100.0,
        unit="rad/s^2/rad",
        doc="floor on |beta| (fin effectiveness): |B1| >= T*beta_min, sign kept from nominal",
    )
    alpha_abs_max_per_s2: float = param(
        30.0,
        mavlink="ALPHA_ABS_MAX",
        lo=0.1,
        hi=1e4,
        unit="1/s^2",
        doc="estimates with |alpha_q|, |alpha_th| or |beta| above this fall back to nominal",
    )
    law_b_floor_fraction: float = param(
        0.3,
        mavlink="LAW_B_FLO_FRA",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="the law flies |B1| >= this share of the nominal B1 at the measured speed while the "
        "authority monitor says ok: the unmodelled heave biases the identified b low (below a "
        "third of nominal on slow plants), and a law dividing by it limit-cycles; a weak fin "
        "the monitor confirms (degraded) is flown as identified (0 = off; above 0.3 the calm "
        "hold it buys lets healthy plants' estimates drift to a false degraded)",
    )
    fin_tau_s: float = param(
        0.1,
        mavlink="FIN_TAU",
        lo=0.0,
        hi=2.0,
        unit="s",
        doc="servo time constant: the regressor uses the mean lagged fin angle over the "
        "period rebuilt from the applied commands (0 = the applied value is already the "
        "measured fin position, or the servo is instantaneous)",
    )
    estimate_bias: bool = param(
        False,
        mavlink="ESTIMATE_BIAS",
        doc="also estimate a constant pitch-acceleration bias d (4th regressor = 1)",
    )
    heave_regressor: bool = param(
        False,
        mavlink="HEAVE_REGRESS",
        doc="also regress on a heave estimate (the depth observer's vertical velocity "
        "w_b + 2 w nu, low-passed at heave_bandwidth_radps); the law adds its term to d",
    )
    heave_bandwidth_radps: float = param(
        1.0,
        mavlink="HEAVE_BW",
        lo=0.01,
        hi=100.0,
        unit="rad/s",
        doc="low-pass of the heave regressor",
    )
    health_window_s: float = param(
        1.0,
        mavlink="HEALTH_WINDOW",
        lo=0.0,
        hi=60.0,
        unit="s",
        doc="health monitor: window of the mean-square one-step errors of the identified and "
        "the nominal model (0 = off: only the alpha_abs_max guard)",
    )
    fallback_ratio: float = param(
        4.0,
        mavlink="FALLBAC_RATIO",
        lo=1.0,
        hi=1e3,
        unit="1",
        doc="diverged: the identified model's mean-square error above this many times the "
        "nominal model's (plus the dead zone squared)",
    )
    fallback_after_s: float = param(
        1.0,
        mavlink="FALLBAC_AFTER",
        lo=0.0,
        hi=60.0,
        unit="s",
        doc="diverged this long: fall back to the nominal model and restart the identifier",
    )
    reengage_ratio: float = param(
        1.0,
        mavlink="REENGAG_RATIO",
        lo=0.1,
        hi=1e3,
        unit="1",
        doc="back: the identified model's mean-square error below this many times the "
        "nominal model's (plus the dead zone squared); below fallback_ratio (hysteresis)",
    )
    reengage_after_s: float = param(
        3.0,
        mavlink="REENGAG_AFTER",
        lo=0.0,
        hi=600.0,
        unit="s",
        doc="back this long: the law uses the identified model again",
    )
    restart_correlation: float = param(
        0.0,
        mavlink="RESTAR_CORREL",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="covariance restart: the a-priori error's normalised correlation with a "
        "regressor (q, theta or the fin) above this for restart_after_s, with the error "
        "above the noise floor, resets P to restart_p*I, the estimate kept (0 = off)",
    )
    restart_window_s: float = param(
        2.0,
        mavlink="RESTAR_WINDOW",
        lo=0.1,
        hi=60.0,
        unit="s",
        doc="covariance restart: window of the error/regressor correlations",
    )
    restart_after_s: float = param(
        1.0,
        mavlink="RESTART_AFTER",
        lo=0.0,
        hi=60.0,
        unit="s",
        doc="covariance restart: the correlation persists this long (then no new restart "
        "for memory_s)",
    )
    restart_p: float = param(
        3.0,
        mavlink="RESTART_P",
        lo=1e-9,
        hi=1e3,
        unit="1",
        doc="covariance restart: P = restart_p*I",
    )

    def __post_init__(self) -> None:
        if self.reengage_ratio >= self.fallback_ratio:
            raise ValueError(
                f"identifier.reengage_ratio ({self.reengage_ratio:g}) must be below "
                f"identifier.fallback_ratio ({self.fallback_ratio:g}): the hysteresis"
            )


@dataclass(frozen=True)
class SurfaceConfig:
    """Sliding surface s = G^T e: designed from poles each tick, or the paper's fixed G."""

    design: str = param(
        "poles",
        mavlink="DESIGN",
        choices=("poles", "paper"),
        doc="'poles': Ackermann from sliding_poles_per_s against the current model; "
        "'paper': the printed G = [1, 0.15, 0.0001] (unstable sliding motion, kept for study)",
    )
    sliding_poles_per_s: tuple[float, ...] = param(
        (-1.5, -1.0, -0.5),
        mavlink="POLE{n}",
        lo=-20.0,
        hi=-0.01,
        unit="1/s",
        doc="continuous sliding poles (theta, depth, integral); discrete = exp(p*T); "
        "with integral off only the first two are used",
    )
    integral: bool = param(
        True,
        mavlink="INTEGRAL",
        doc="integral of depth error as a 4th surface state (removes steady offsets)",
    )
    integral_limit_ms: float = param(
        20.0, mavlink="INT_LIM", lo=0.0, hi=1e4, unit="m s", doc="clamp on the depth-error integral"
    )
    pitch_demand_limit: bool = param(
        True,
        mavlink="PIT_DEM_LIM",
        doc="bound the pitch the surface asks for (theta_r minus its depth-error and integral "
        "terms over g2) to the reference's pitch limit (sin(theta_max) - tracking margin): a "
        "depth error far off the reference is not traded for pitch beyond the limit",
    )
    authority_reference_rad: float = param(
        math.radians(20.0),
        mavlink="AUTHORI_REF",
        lo=0.0,
        hi=math.radians(45.0),
        unit="rad",
        doc="fin limit the sliding poles are tuned for: with a lower law.elevator_limit_rad "
        "the poles are scaled by (limit/reference)^(1/4), a slower surface that asks for "
        "less fin per metre of depth error (0 = off; a higher limit never speeds them up)",
    )
    integral_zone_m: float = param(
        2.0,
        mavlink="INT_ZONE",
        lo=0.0,
        hi=1e3,
        unit="m",
        doc="integrate only while |z - z_r| is below this (no wind-up on gross errors)",
    )
    integral_max_ref_pitch_rate_radps: float = param(
        0.03,
        mavlink="IN_MA_RE_PI",
        lo=0.0,
        hi=10.0,
        unit="rad/s",
        doc="integrate only while the reference pitch rate |q_r| is below this: in a steady "
        "dive or hold, not in a pitch-over or pull-out, whose depth lag is not a trim "
        "(10 = always)",
    )


@dataclass(frozen=True)
class LawConfig:
    """Equivalent control (eq. 18) plus the sign-corrected saturated switching term (20, 24).

    In the boundary layer ``s(k+1) = (1 - K/Delta) s(k)``: ``0 < K/Delta < 2`` is
    required (checked here, so a bad file or PARAM_SET is refused at load).
    """

    switching_gain_radps: float = param(
        0.04,
        mavlink="SW_GAIN",
        lo=1e-6,
        hi=10.0,
        unit="rad/s",
        doc="K: per-tick reaching decrement of s",
    )
    boundary_layer_radps: float = param(
        0.28,
        mavlink="BND_LAYER",
        lo=1e-6,
        hi=10.0,
        unit="rad/s",
        doc="Delta: boundary-layer half width on s",
    )
    gain_reference_hz: float = param(
        20.0,
        mavlink="GAIN_REF",
        lo=0.0,
        hi=1000.0,
        unit="Hz",
        doc="tick rate at which K is specified; at other rates K is rescaled to keep the "
        "same in-layer contraction per second (0 = K is per tick at any rate)",
    )
    elevator_limit_rad: float = param(
        math.radians(20.0),
        mavlink="ELEV_LIM",
        lo=math.radians(5.0),
        hi=math.radians(45.0),
        unit="rad",
        doc="stern-plane clamp (at least 5 deg: with less the fin cannot hold the REMUS's trim "
        "and its depth against the current; with none, the reference follows a drifting "
        "vehicle 2 m past the target)",
    )
    safe_elevator_rad: float = param(
        0.0,
        mavlink="SAFE_ELEV",
        lo=-math.radians(45.0),
        hi=math.radians(45.0),
        unit="rad",
        doc="output on any non-finite input or result (trim; > 0 is nose-down for REMUS)",
    )

    def __post_init__(self) -> None:
        ratio = self.switching_gain_radps / self.boundary_layer_radps
        if not 0.0 < ratio < 2.0:
            raise ValueError(
                f"switching_gain/boundary_layer = {ratio:g} must be in (0, 2): "
                "inside the layer s(k+1) = (1 - K/Delta) s(k)"
            )
        if abs(self.safe_elevator_rad) > self.elevator_limit_rad:
            raise ValueError("safe_elevator_rad must lie within +-elevator_limit_rad")


@dataclass(frozen=True)
class GovernorConfig:
    """Reference governor: a smooth [q_r, theta_r, z_r] consistent with the model kinematics.

    Depth rate is limited to ``u0*sin(theta_max)``; ``theta_r = -z_r_dot/u0``;
    ``q_r = theta_r_dot`` with its own rate and acceleration limits, so a 10 m step
    asks for neither more pitch nor more fin than the vehicle has.
    """

    theta_max_rad: float = param(
        math.radians(30.0),
        mavlink="THETA_MAX",
        lo=math.radians(1.0),
        hi=math.radians(60.0),
        unit="rad",
        doc="pitch limit of the reference (sets the pitch-limited settling bound)",
    )
    pitch_rate_max_radps: float = param(
        0.3, mavlink="PIT_RATE_MAX", lo=0.01, hi=2.0, unit="rad/s", doc="limit on q_r"
    )
    pitch_accel_max_radps2: float = param(
        0.35,
        mavlink="PIT_ACC_MAX",
        lo=0.05,
        hi=10.0,
        unit="rad/s^2",
        doc="limit on q_r_dot (fin authority); at least 0.05: below it the pitch follower "
        "overshoots its command and rings (0.02: the reference 5.4 m past the target)",
    )
    pitch_bandwidth_radps: float = param(
        2.0,
        mavlink="PIT_BW",
        lo=0.1,
        hi=20.0,
        unit="rad/s",
        doc="natural frequency of the theta_r follower",
    )
    fin_authority_fraction: float = param(
        0.7,
        mavlink="FIN_AUT_FRAC",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="share of the model's fin authority |beta|*limit the reference may use for pitch "
        "acceleration (0 = off)",
    )
    hold_authority_fraction: float = param(
        0.0,
        mavlink="HOL_AUT_FRAC",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="share of the fin authority that may hold pitch against the model's restoring "
        "moment: caps theta_r where |alpha_th|*sin(theta) exceeds it (0 = off)",
    )
    tracking_feedback_per_s: float = param(
        0.3,
        mavlink="TRACK_FEEDBA",
        lo=0.0,
        hi=10.0,
        unit="1/s",
        doc="closed-loop reference model: depth-rate command gains k*(z - z_r), pulling the "
        "reference back toward a vehicle that lags it (0 = open-loop reference)",
    )
    tracking_margin_rad: float = param(
        0.0,
        mavlink="TRACK_MARGIN",
        lo=0.0,
        hi=math.radians(20.0),
        unit="rad",
        doc="the controller keeps the reference pitch and the surface's pitch demand this far "
        "inside sin(theta_max): room for the vehicle's own overshoot of the reference pitch",
    )
    depth_time_constant_s: float = param(
        1.5,
        mavlink="DEP_T_C",
        lo=0.1,
        hi=100.0,
        unit="s",
        doc="z_r approach time constant near the target",
    )
    sine_kinematics: bool = param(
        True,
        mavlink="SINE_KINEMAT",
        doc="depth kinematics z_dot = -u0 sin(theta) + w_b in the reference, the depth observer "
        "and the law's depth row, and the pitch limit bounds theta itself (false: the "
        "small-angle -u0 theta, with theta bounded by sin(theta_max))",
    )
    braking_pitch_rate_radps: float = param(
        0.1,
        mavlink="BRA_PIT_RATE",
        lo=0.01,
        hi=2.0,
        unit="rad/s",
        doc="braking curve: the depth-rate command is also bounded by sqrt(2 u0 q_b |z_t - z_r|), "
        "the rate a pitch-out at q_b can stop within the remaining distance; at most "
        "pitch_rate_max_radps and half pitch_bandwidth_radps (without it the reference "
        "overshoots the target)",
    )
    drift_in_rate_limit: bool = param(
        True,
        mavlink="DR_IN_RA_LIM",
        doc="the depth-rate limit is w_b +- u0 sin(theta_max) (the estimated drift adds to what "
        "the pitch gives) instead of +- u0 sin(theta_max)",
    )
    braking_speed_exponent: float = param(
        0.5,
        mavlink="BRA_SPE_EXPO",
        lo=0.0,
        hi=3.0,
        unit="1",
        doc="the braking pitch rate scales with (u0/braking_reference_speed_mps)^n: a slow "
        "vehicle (less fin authority, more heave lag) starts its pitch-out earlier (0 = off)",
    )
    braking_reference_speed_mps: float = param(
        1.5,
        mavlink="BRA_REF_SPEE",
        lo=0.1,
        hi=10.0,
        unit="m/s",
        doc="speed at which braking_pitch_rate_radps holds",
    )
    braking_heave_m_per_radian: float = param(
        0.55,
        mavlink="BRAKIN_HEAVE",
        lo=0.0,
        hi=5.0,
        unit="m/rad",
        doc="the braking distance is shortened by this times the pitch the pull-out still has "
        "to take out (|theta_hold - theta_r|, while theta_r points toward the target): the "
        "depth the pull-out's heave adds, which the model's kinematics leave out (0 = off; "
        "the REMUS quasi-steady heave per radian, (m + Z_uq)/(-Z_uw), is 0.88)",
    )
    leash_m: float = param(
        0.12,
        mavlink="LEASH",
        lo=0.0,
        hi=100.0,
        unit="m",
        doc="the reference depth is kept within this distance of the vehicle's: a vehicle "
        "pushed further away (a displacement, a disturbance) pulls z_r along, and the "
        "governor plans the way back (0 = off)",
    )

    def __post_init__(self) -> None:
        # The braking curve plans a pitch-out at braking_pitch_rate_radps: a reference that
        # cannot turn that fast, or follows its pitch command slower than that, overshoots
        # the target by metres when the limit is lowered mid-dive.
        q_b = self.braking_pitch_rate_radps
        if q_b > self.pitch_rate_max_radps:
            raise ValueError(
                f"governor.pitch_rate_max_radps {self.pitch_rate_max_radps:g} is below the "
                f"braking pitch rate {q_b:g} (governor.braking_pitch_rate_radps): the "
                "reference could not pitch out as its braking curve plans"
            )
        if q_b > 0.5 * self.pitch_bandwidth_radps:
            raise ValueError(
                f"governor.pitch_bandwidth_radps {self.pitch_bandwidth_radps:g} is below the "
                f"minimum {2.0 * q_b:g} (twice governor.braking_pitch_rate_radps): the pitch "
                "follower would be slower than the braking pitch-out"
            )


@dataclass(frozen=True)
class ObserverConfig:
    """State observer of the SMC: depth with a vertical-velocity bias, and pitch.

    Depth: ``z_dot = -u0*theta + w_b``. ``z_hat`` (filtered depth, no lag: it is
    predicted by the kinematics) replaces the 2 cm-noisy pressure depth in the
    surface, and ``w_b`` (current, net buoyancy drift, angle of attack) is the paper's
    disturbance ``d`` of the depth row, fed forward in the equivalent control and in
    the reference: ``z_hat += T*(-u0*theta_hat + w_b + 2w*nu)``, ``w_b += T*wb^2*nu``,
    ``nu = z - z_hat`` (error dynamics ``s^2 + 2w s + wb^2``).

    Pitch (``pitch_enabled``): ``q_hat`` is predicted by the current model's first row
    (``A11 q_hat + A12 theta_hat + B1 u_fin + d_q``, the identified one for asmc) and
    corrected toward the gyro with gain ``1 - exp(-w_q T)``; ``d_q`` (model error as a
    per-tick pitch-rate bias) integrates the same innovation with gain ``(w_d T)^2``;
    ``theta_hat`` integrates the measured rate (trapezoid) and is corrected toward the
    attitude sample with gain ``1 - exp(-w_th T)`` (a complementary filter: no model,
    no lag for an unbiased gyro). The law then sees ``(q_hat, theta_hat, z_hat)``.
    """

    enabled: bool = param(
        True, mavlink="ENABLED", doc="use the observer (else the raw depth, d = 0)"
    )
    bandwidth_radps: float = param(
        1.5,
        mavlink="BANDWIDTH",
        lo=0.01,
        hi=20.0,
        unit="rad/s",
        doc="depth correction rate: gain 2*w on nu",
    )
    bias_bandwidth_radps: float = param(
        0.3,
        mavlink="BIAS_BW",
        lo=0.0,
        hi=20.0,
        unit="rad/s",
        doc="drift correction: w_b gain wb^2 on nu (w = wb: critically damped; wb < w: "
        "w_b follows only slow drift such as currents and buoyancy, not manoeuvres)",
    )
    feedforward: bool = param(
        True, mavlink="FEEDFORWARD", doc="feed w_b forward in the model's depth row"
    )
    bias_limit_mps: float = param(
        1.0,
        mavlink="BIAS_LIMIT",
        lo=0.0,
        hi=5.0,
        unit="m/s",
        doc="clamp on the vertical-velocity bias w_b",
    )
    jump_gate_m: float = param(
        0.25,
        mavlink="JUMP_GATE",
        lo=0.0,
        hi=100.0,
        unit="m",
        doc="an innovation above this is a depth jump (displacement): z_hat re-seeded to "
        "the measurement, w_b left alone, so a jump is not read as drift (0 = off)",
    )
    cruise_drift_time_s: float = param(
        1.0,
        mavlink="CRUI_DRIF_T",
        lo=0.0,
        hi=100.0,
        unit="s",
        doc="cruise drift learning: a vehicle running ahead of its reference in the "
        "pitch-limited cruise takes z_r along and its lead goes into w_b with this time "
        "constant (the drift the slow estimate has not caught yet; 0 = off)",
    )
    pitch_enabled: bool = param(
        True,
        mavlink="PIT_ENABLED",
        doc="estimate q and theta (pitch observer) instead of using the raw samples",
    )
    pitch_rate_bandwidth_radps: float = param(
        5.0,
        mavlink="PIT_RATE_BW",
        lo=0.1,
        hi=200.0,
        unit="rad/s",
        doc="q_hat correction toward the gyro: gain 1 - exp(-w*T) on the innovation "
        "(high = trust the gyro, low = trust the model)",
    )
    pitch_rate_bias_bandwidth_radps: float = param(
        3.0,
        mavlink="PI_RA_BI_BW",
        lo=0.0,
        hi=20.0,
        unit="rad/s",
        doc="model-error bias d_q of the pitch-rate prediction: gain (w*T)^2 (0 = off)",
    )
    pitch_bandwidth_radps: float = param(
        0.7,
        mavlink="PIT_BW",
        lo=0.01,
        hi=200.0,
        unit="rad/s",
        doc="theta_hat correction toward the attitude sample (complementary filter with "
        "the integrated gyro): gain 1 - exp(-w*T)",
    )

    def __post_init__(self) -> None:
        # error dynamics s^2 + 2w s + wb^2: damping w/wb; below 1 the drift estimate rings
        # and the reference, which flies it, overshoots (0.8 m at wb = 20, w = 1.5)
        if self.bias_bandwidth_radps > self.bandwidth_radps:
            raise ValueError(
                f"bias_bandwidth_radps {self.bias_bandwidth_radps:g} is above the maximum "
                f"{self.bandwidth_radps:g} (bandwidth_radps: the drift estimate would ring)"
            )


@dataclass(frozen=True)
class FixedModelObserverConfig(ObserverConfig):
    """The observer of the fixed-model SMC (``smc``): its own setting, so that tuning the
    adaptive controller's observer does not move the baseline.

    Its pitch-rate prediction uses the fixed nominal model, 25-40 % off the effective
    plant, so it trusts the gyro more (10 rad/s); its drift estimate stays at 0.2 rad/s.
    """

    bias_bandwidth_radps: float = param(
        0.2,
        mavlink="BIAS_BW",
        lo=0.0,
        hi=20.0,
        unit="rad/s",
        doc="drift correction: w_b gain wb^2 on nu (w = wb: critically damped; wb < w: "
        "w_b follows only slow drift such as currents and buoyancy, not manoeuvres)",
    )
    cruise_drift_time_s: float = param(
        0.0,
        mavlink="CRUI_DRIF_T",
        lo=0.0,
        hi=100.0,
        unit="s",
        doc="cruise drift learning: a vehicle running ahead of its reference in the "
        "pitch-limited cruise takes z_r along and its lead goes into w_b with this time "
        "constant (the drift the slow estimate has not caught yet; 0 = off)",
    )
    pitch_rate_bandwidth_radps: float = param(
        10.0,
        mavlink="PIT_RATE_BW",
        lo=0.1,
        hi=200.0,
        unit="rad/s",
        doc="q_hat correction toward the gyro: gain 1 - exp(-w*T) on the innovation "
        "(high = trust the gyro, low = trust the model)",
    )


@dataclass(frozen=True)
class PidConfig:
    """Cascaded PID baseline: depth PID -> pitch reference (clamped) -> pitch PID -> elevator.

    As ArduSub, MOOS-IvP pMarinePID and DUNE: conditional-integration anti-windup on
    both loops, derivative on measurement (pitch rate, depth rate from pitch and speed).
    """

    depth_kp_radpm: float = param(
        0.12, mavlink="DEPTH_KP", lo=0.0, hi=10.0, unit="rad/m", doc="depth P"
    )
    depth_ki_radpms: float = param(
        0.01, mavlink="DEPTH_KI", lo=0.0, hi=10.0, unit="rad/(m s)", doc="depth I"
    )
    depth_kd_radspm: float = param(
        0.1,
        mavlink="DEPTH_KD",
        lo=0.0,
        hi=10.0,
        unit="rad s/m",
        doc="depth D (on measured depth rate)",
    )
    depth_integral_limit_rad: float = param(
        math.radians(10.0),
        mavlink="DEP_INT_LIM",
        lo=0.0,
        hi=1.0,
        unit="rad",
        doc="clamp on the depth I contribution",
    )
    depth_integral_zone_m: float = param(
        1.0,
        mavlink="DEP_INT_ZONE",
        lo=0.0,
        hi=1e3,
        unit="m",
        doc="integrate depth error only within this band",
    )
    pitch_max_rad: float = param(
        math.radians(30.0),
        mavlink="PITCH_MAX",
        lo=math.radians(1.0),
        hi=math.radians(60.0),
        unit="rad",
        doc="clamp on the pitch reference",
    )
    pitch_kp: float = param(3.0, mavlink="PITCH_KP", lo=0.0, hi=50.0, unit="rad/rad", doc="pitch P")
    pitch_ki_per_s: float = param(
        0.1, mavlink="PITCH_KI", lo=0.0, hi=50.0, unit="1/s", doc="pitch I"
    )
    pitch_kd_s: float = param(
        0.6, mavlink="PITCH_KD", lo=0.0, hi=50.0, unit="s", doc="pitch D (on pitch rate)"
    )
    pitch_integral_limit_rad: float = param(
        math.radians(10.0),
        mavlink="PIT_INT_LIM",
        lo=0.0,
        hi=1.0,
        unit="rad",
        doc="clamp on the pitch I contribution",
    )
    reference: str = param(
        "governor",
        mavlink="REFERENCE",
        choices=("governor", "step"),
        doc="governor: track the reference governor's (q_r, theta_r, z_r), as the sliding "
        "controllers do, with the model's fin feed-forward; step: the raw target",
    )
    gains: str = param(
        "model",
        mavlink="GAINS",
        choices=("model", "fixed"),
        doc="model: pitch and depth gains placed from the nominal model at the measured speed "
        "(pitch_bandwidth_radps, depth_bandwidth_radps); fixed: the declared kp/ki/kd",
    )
    pitch_bandwidth_radps: float = param(
        3.0,
        mavlink="PIT_BW",
        lo=0.05,
        hi=20.0,
        unit="rad/s",
        doc="gains model: double pole of the pitch loop",
    )
    depth_bandwidth_radps: float = param(
        0.8,
        mavlink="DEP_BW",
        lo=0.01,
        hi=10.0,
        unit="rad/s",
        doc="gains model: depth loop rate (P w_z/u0, I w_z^2/(4 u0): double pole at -w_z/2)",
    )
    feedforward: bool = param(
        True,
        mavlink="FEEDFORWARD",
        doc="reference governor: add the model's fin for the reference's pitch motion",
    )


@dataclass(frozen=True)
class ControlConfig:
    """The whole control core: which controller, and every piece's parameters."""

    controller: str = param(
        "asmc",
        mavlink="AP_CONTROLLER",
        choices=CONTROLLERS,
        doc="asmc: adaptive SMC; smc: same law, fixed nominal model; pid: cascaded PID",
    )
    vehicle: VehicleNominal = section(
        VehicleNominal, doc="nominal model coefficients", mavlink="VEH"
    )
    identifier: IdentifierConfig = section(IdentifierConfig, doc="online identifier", mavlink="ID")
    surface: SurfaceConfig = section(SurfaceConfig, doc="sliding surface", mavlink="SURF")
    law: LawConfig = section(LawConfig, doc="sliding-mode law and output limits", mavlink="LAW")
    governor: GovernorConfig = section(GovernorConfig, doc="reference governor", mavlink="GOV")
    observer: ObserverConfig = section(
        ObserverConfig, doc="depth and pitch observer (asmc)", mavlink="OBSE"
    )
    smc_observer: FixedModelObserverConfig = section(
        FixedModelObserverConfig,
        doc="depth and pitch observer of the fixed-model SMC (smc)",
        mavlink="SMCO",
    )
    pid: PidConfig = section(PidConfig, doc="cascaded PID baseline", mavlink="PID")
    authority: AuthorityConfig = section(
        AuthorityConfig, doc="stern-plane authority monitor", mavlink="AUTH"
    )
    gains: str = param(
        "model",
        mavlink="AP_GAINS",
        choices=("model", "declared"),
        doc="model: the sliding poles are the declared ones (tuned on REMUS) times "
        "min(1, r)^(1/4), r the vehicle's fin authority |M_uu_delta|/(Iyy - M_qdot) over "
        "REMUS's (autopilot/control/design.py); declared: the declared poles as they are",
    )

    def __post_init__(self) -> None:
        if self.surface.design == "poles":
            n_need = 3 if self.surface.integral else 2
            if len(self.surface.sliding_poles_per_s) < n_need:
                raise ValueError(
                    f"surface.sliding_poles_per_s needs {n_need} poles "
                    f"(integral={self.surface.integral}), got "
                    f"{len(self.surface.sliding_poles_per_s)}"
                )
        if self.vehicle.min_speed_mps >= self.vehicle.max_speed_mps:
            raise ValueError("vehicle.min_speed_mps must be below vehicle.max_speed_mps")
