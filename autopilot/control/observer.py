"""The sliding-mode law's state observer: what ``q, theta, z`` the law sees.

Two filters of :class:`ObserverConfig`, one block:

* the pitch observer (``pitch_*``): ``q_hat`` predicted with the law's model row and the
  mean fin of the last period, corrected toward the gyro, with a model-error bias
  ``d_q``; ``theta_hat`` a complementary filter of the integrated gyro and the attitude;
* the depth observer: ``z_hat`` from the kinematics ``-u0 theta`` (or ``sin theta``) plus a
  vertical drift ``w_b`` (current, sink), a jump gate for displacements, and the cruise
  drift learning that the governor's pull-ahead feeds.

Pure: numbers in, numbers out; :meth:`StateObserver.reset` forgets every estimate,
:meth:`StateObserver.status` is a snapshot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.model import DiscreteModel
from autopilot.control.types import NAN, clamp
from auv_common.settings import param


@dataclass(frozen=True)
class ObserverConfig:
    """State observer of the SMC: depth with a vertical-velocity bias, and pitch.

    Depth: ``z_dot = -u0*theta + w_b``; ``z_hat`` (predicted by the kinematics, so no lag)
    replaces the 2 cm-noisy pressure depth in the surface, and ``w_b`` (current, net buoyancy
    drift, angle of attack) is the paper's disturbance ``d`` of the depth row, fed forward in
    the equivalent control and in the reference (error dynamics ``s^2 + 2w s + wb^2``). Pitch
    (``pitch_enabled``): ``q_hat`` is predicted by the current model's first row plus a
    pitch-rate bias ``d_q`` and corrected toward the gyro; ``theta_hat`` integrates the
    measured rate and is corrected toward the attitude (a complementary filter). The law then
    sees ``(q_hat, theta_hat, z_hat)``; the update equations: docs/control.md section 6.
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
class ObserverStatus:
    """The observer's estimates after its last step (NaN where it has none)."""

    q_hat_radps: float
    theta_hat_rad: float
    pitch_rate_bias: float  # d_q, rad/s per tick
    z_hat_m: float
    drift_mps: float  # w_b, + down
    vertical_velocity_mps: float  # w_b + 2 w nu
    depth_jump: bool  # the jump gate fired on the last depth step


@dataclass(slots=True)
class _Gains:
    """The observer's per-period gains (exactly the expressions of the steps: no bit moves)."""

    dt_s: float
    lq: float  # 1 - exp(-w_q T)
    wd2: float  # (w_d T)^2
    lth: float  # 1 - exp(-w_th T)
    lz: float  # 2 w T
    lwb: float  # wb^2 T


class StateObserver:
    """Pitch and depth observer of one controller (its own ``ObserverConfig`` section).

    ``fin_limit_rad`` bounds the pitch-rate bias (a model error larger than the whole fin
    authority is not a bias); ``sine_kinematics`` selects ``-u0 sin(theta)`` for the depth
    prediction.
    """

    def __init__(self, cfg: ObserverConfig, fin_limit_rad: float, sine_kinematics: bool) -> None:
        self.reconfigure(cfg, fin_limit_rad, sine_kinematics)
        self.reset()

    def reconfigure(self, cfg: ObserverConfig, fin_limit_rad: float, sine_kinematics: bool) -> None:
        """New setting live; the estimates are kept."""
        self.cfg = cfg
        self.fin_limit_rad = fin_limit_rad
        self.sine_kinematics = sine_kinematics
        self._gains: _Gains | None = None

    def reset(self) -> None:
        """Forget every estimate."""
        self.theta_seen: float | None = None  # the pitch the law used last tick
        self._z_hat = NAN
        self.w_b = 0.0  # the depth observer's vertical drift (m/s, + down)
        self.depth_jump = False  # the jump gate fired this tick
        self.w_obs = 0.0  # the vertical velocity w_b + 2 w nu (m/s)
        self._q_hat = NAN
        self._th_hat = NAN
        self._d_q = 0.0
        self._q_meas_prev = NAN

    def gap(self) -> None:
        """A tick the law did not run: both filters re-seed from the next samples."""
        self.theta_seen = None
        self._q_hat = NAN

    def status(self) -> ObserverStatus:
        """The estimates now."""
        return ObserverStatus(
            q_hat_radps=self._q_hat,
            theta_hat_rad=self._th_hat,
            pitch_rate_bias=self._d_q,
            z_hat_m=self._z_hat,
            drift_mps=self.w_b,
            vertical_velocity_mps=self.w_obs,
            depth_jump=self.depth_jump,
        )

    @property
    def learns_drift(self) -> bool:
        """Cruise drift learning is on (it needs the depth observer and its feed-forward)."""
        oc = self.cfg
        return oc.cruise_drift_time_s > 0.0 and oc.enabled and oc.feedforward

    def _period(self, dt_s: float) -> _Gains:
        g = self._gains
        if g is not None and g.dt_s == dt_s:
            return g
        oc = self.cfg
        wd_t = oc.pitch_rate_bias_bandwidth_radps * dt_s
        wb = oc.bias_bandwidth_radps
        g = self._gains = _Gains(
            dt_s=dt_s,
            lq=1.0 - math.exp(-oc.pitch_rate_bandwidth_radps * dt_s),
            wd2=wd_t * wd_t,
            lth=1.0 - math.exp(-oc.pitch_bandwidth_radps * dt_s),
            lz=2.0 * oc.bandwidth_radps * dt_s,
            lwb=wb * wb * dt_s,
        )
        return g

    def pitch(
        self, q_m: float, th_m: float, model: DiscreteModel, u_fin: float, dt_s: float
    ) -> tuple[float, float]:
        """Pitch observer step; returns ``(q_hat, theta_hat)`` (the samples when off).

        ``model`` is the first row used by the law this tick (with its period), ``u_fin``
        the mean stern-plane angle over the last period (the identifier's fin-lag model).
        """
        oc = self.cfg
        q_prev = self._q_meas_prev
        self._q_meas_prev = q_m
        if not oc.pitch_enabled:
            self._q_hat = NAN  # re-seeded from the samples if enabled again live
            return q_m, th_m
        q_hat = self._q_hat
        if not (math.isfinite(q_hat) and math.isfinite(q_prev)):
            self._q_hat, self._th_hat, self._d_q = q_m, th_m, 0.0
            return q_m, th_m
        pg = self._period(dt_s)
        a11, a12, b1, t = model
        q_pred = a11 * q_hat + a12 * self._th_hat + b1 * u_fin + self._d_q
        nu = q_m - q_pred
        q_hat = q_pred + pg.lq * nu
        # a model error larger than the whole fin authority is not a bias: bounded by it
        self._d_q = clamp(self._d_q + pg.wd2 * nu, abs(b1) * self.fin_limit_rad)
        th_pred = self._th_hat + 0.5 * t * (q_prev + q_m)
        th_hat = th_pred + pg.lth * (th_m - th_pred)
        self._q_hat, self._th_hat = q_hat, th_hat
        return q_hat, th_hat

    def depth(self, z_meas: float, u0: float, dt_s: float) -> float:
        """Depth observer step; returns the depth the law uses (the sample when off)."""
        oc = self.cfg
        self.depth_jump = False
        if not oc.enabled:
            self.w_b = 0.0
            return z_meas
        th_prev = self.theta_seen
        if th_prev is None or not math.isfinite(self._z_hat):
            self._z_hat = z_meas
            return z_meas
        pg = self._period(dt_s)
        if self.sine_kinematics:
            th_prev = math.sin(th_prev)
        z_pred = self._z_hat + pg.dt_s * (-u0 * th_prev + self.w_b)
        nu = z_meas - z_pred
        if oc.jump_gate_m > 0.0 and abs(nu) > oc.jump_gate_m:
            self._z_hat = z_meas
            self.depth_jump = True  # read by the cruise drift learning: a jump is not drift
            return z_meas
        self._z_hat = z_pred + pg.lz * nu
        self.w_obs = self.w_b + pg.lz / pg.dt_s * nu
        self.w_b = clamp(self.w_b + pg.lwb * nu, oc.bias_limit_mps)
        return self._z_hat

    def learn_drift(self, lead_m: float, u0: float, pitch_lim_rad: float, dt_s: float) -> None:
        """Cruise drift learning (``cruise_drift_time_s``; only when :attr:`learns_drift`).

        The drift estimate ``w_b`` converges with the depth observer's slow pole
        (``wb^2 / 2w``, 33 s at the defaults): a 10 m step is over before it has the
        current. In the pitch-limited cruise the governor moves ``z_r`` to a vehicle
        running ahead of it (``ReferenceGovernor.pull_ahead``: ``lead_m``, m per tick),
        so the fin keeps the pitch at the limit instead of holding the vehicle back to
        the model's rate, and the lead is added to ``w_b`` with the time constant
        ``tau``: an integrator on the rate the vehicle outruns the model's kinematics by.

        A jump is not drift: on a tick the jump gate fired nothing is learnt, and a lead
        is learnt only up to what the pitch-limited rate ``u0 sin(pitch_lim_rad)`` covers
        in one tick.
        """
        if lead_m != 0.0 and not self.depth_jump:
            most = dt_s * u0 * math.sin(pitch_lim_rad)
            self.w_b = clamp(
                self.w_b + clamp(lead_m, most) / self.cfg.cruise_drift_time_s,
                self.cfg.bias_limit_mps,
            )
