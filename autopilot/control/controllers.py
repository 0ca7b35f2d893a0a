"""The controllers behind :class:`autopilot.control.types.Controller`.

* :class:`SlidingModeController` -- the paper's discrete sliding-mode depth law with
  the reference governor, the depth-error integral, a kinematic depth observer and a
  pitch observer (:class:`~autopilot.control.config.ObserverConfig`: the law sees
  estimated ``q, theta, z``, not raw samples); ``adaptive=True`` ("asmc")
  rebuilds ``A0, B`` each tick from the online identifier, ``adaptive=False`` ("smc")
  uses the fixed nominal REMUS model (scheduled with the measured speed).
* the cascaded PID baseline lives in :mod:`autopilot.control.pid`.

Both are pure: ``step(meas, target_depth_m, dt_s)`` -> elevator (rad), clamped and
always finite; any non-finite input gives the configured safe position and leaves
the internal state as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.authority import AuthorityMonitor
from autopilot.control.config import ControlConfig, ObserverConfig
from autopilot.control.governor import Reference, ReferenceGovernor
from autopilot.control.identifier import RlsIdentifier, fin_lag_weights, fin_mean_step
from autopilot.control.law import sliding_law
from autopilot.control.model import ContinuousParams, DiscreteModel, model_speed, nominal_params
from autopilot.control.observer import StateObserver
from autopilot.control.surface import PAPER_G, design_surface_fast
from autopilot.control.types import NAN, ControlStatus, Measurement, clamp, finite_inputs


@dataclass(slots=True)
class _StepRecord:
    """What one sliding-mode step leaves for :meth:`SlidingModeController.status`.

    Kept as plain named slots and turned into the frozen :class:`ControlStatus` only when
    somebody asks (building the frozen snapshot every tick costs more than the law).
    """

    elevator_cmd_rad: float
    ref_depth_m: float
    ref_pitch_rad: float
    ref_pitch_rate_radps: float
    s: float
    model: DiscreteModel
    pred_error: float
    integral: float
    saturated: bool
    switching_saturated: bool
    estimator_frozen: bool
    fallback: bool
    law_scale: float
    drift_mps: float


@dataclass(slots=True)
class _PeriodGains:
    """Per-tick constants that depend only on the period and the configuration.

    Recomputed when ``dt_s`` changes or on :meth:`SlidingModeController.reconfigure`;
    each is exactly the expression the stage would evaluate (so caching changes no bit).
    """

    dt_s: float
    switching_gain: float  # K_T (see _switching_gain)
    fin_decay: float  # exp(-T/tau)
    fin_share: float  # (tau/T)(1 - exp(-T/tau))
    alpha_lim: float  # alpha_abs_max*T
    pitch_lim: float  # reference pitch limit when it does not depend on the model (else NaN)


@dataclass(slots=True)
class _Health:
    """The identifier's health monitor (see :meth:`SlidingModeController._judge_health`)."""

    j_id: float = NAN  # mean-square one-step error of the identified model, (rad/s)^2
    j_nom: float = NAN  # the same for the nominal model on the same samples
    bad_s: float = 0.0  # how long the identified model has been judged diverged
    good_s: float = 0.0  # how long, in fallback, it has been judged back
    fallback: bool = False
    fallbacks: int = 0  # divergences detected since reset()
    # covariance restart (see SlidingModeController._judge_restart)
    s_ep: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # EWMA eps*phi_i
    s_pp: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # EWMA phi_i^2
    s_ee: float = 0.0  # EWMA eps^2 on the restart window
    biased_s: float = 0.0  # how long the error has been correlated with a regressor
    holdoff_s: float = 0.0  # no new restart before this has run down
    restarts: int = 0  # covariance restarts since reset()
    correlation: float = 0.0  # the last max_i |corr(eps, phi_i)|
    bound_out: bool = False  # the |alpha| guard holds the nominal model
    bound_in_s: float = 0.0  # how long the estimate has been back inside 0.9 of the bound


class SlidingModeController:
    """Discrete sliding-mode depth controller, adaptive (identifier) or fixed-model.

    One tick (:meth:`step`) runs named stages in order: :meth:`_schedule` (speed ->
    nominal model), :meth:`_fin_mean` (the fin the plant had), :meth:`_identify` (the
    model the law uses, with its guard), the authority monitor's say on that model's
    ``B1`` (:meth:`_scaled`: a nominal-model law scaled down for a confirmed weak fin;
    :meth:`_floored`: the adaptive law's floor while the fin is not known to be weak),
    the observers (:meth:`_observe_pitch`,
    :meth:`_observe`), :meth:`_reference` (governor), :meth:`_surface` and
    :meth:`_pitch_demand` (the surface), the law, :meth:`_limit` (the fin clamp) and
    :meth:`_integrate` (the depth-error integral with anti-windup).
    """

    def __init__(self, cfg: ControlConfig, adaptive: bool = True) -> None:
        self.adaptive = adaptive
        self.name = "asmc" if adaptive else "smc"
        self.cfg = cfg
        self.governor = ReferenceGovernor(cfg.governor)
        self.identifier: RlsIdentifier | None = None
        self.authority = AuthorityMonitor(cfg.authority)
        self.observer = StateObserver(
            self.observer_cfg, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self.reset()

    @property
    def observer_cfg(self) -> ObserverConfig:
        """This controller's observer setting: ``observer`` (asmc) or ``smc_observer`` (smc)."""
        return self.cfg.observer if self.adaptive else self.cfg.smc_observer

    # -- lifecycle -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget estimates, integral, reference and the last sample."""
        self.governor.reset()
        self.authority.reset()
        self.identifier = None
        self._id_dt_s = NAN
        self._id_speed_mps = NAN
        self._health = _Health()
        self._prev: tuple[float, float] | None = None
        self._fin_hat = NAN
        self._xi = 0.0
        self.observer.reset()
        self._w_heave = 0.0  # its low-pass: the identifier's heave regressor (m/s)
        self._c_heave = 0.0  # the model's heave coefficient in use (rad/s per m/s, per tick)
        self._surface_key: tuple[float, float] | None = None
        self._nom_key: tuple[float, float] | None = None
        self._nom = DiscreteModel(1.0, 0.0, 0.0, NAN)
        self._g: tuple[float, ...] = PAPER_G
        self._status: ControlStatus | None = ControlStatus(
            controller=self.name, elevator_cmd_rad=self.cfg.law.safe_elevator_rad
        )
        self._record: _StepRecord | None = None
        self._gains: _PeriodGains | None = None

    def reset_identifier(self) -> None:
        """Restart the identifier from the nominal prior (the rest of the state is kept)."""
        self.identifier = None
        self._health = _Health()
        self._prev = None

    def reconfigure(self, cfg: ControlConfig) -> None:
        """Apply new gains and limits live; estimates, covariance and integral are kept."""
        self.cfg = cfg
        self.governor.reconfigure(cfg.governor)
        self.authority.reconfigure(cfg.authority)
        self.observer.reconfigure(
            self.observer_cfg, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self._surface_key = None
        self._nom_key = None
        self._gains = None
        if not (cfg.surface.integral and cfg.surface.design == "poles"):
            self._xi = 0.0
        ident = self.identifier
        if ident is not None:
            if ident.n != self._id_size(cfg):
                self.identifier = None  # regression changed shape: restart it from the prior
            else:
                self._tune_identifier(ident, self._id_dt_s)

    def status(self) -> ControlStatus:
        """Internals after the last step."""
        st = self._status
        if st is None:
            r = self._record
            assert r is not None  # a step that clears the snapshot leaves a record
            a1, a2, b = r.model.paper()
            st = self._status = ControlStatus(
                controller=self.name,
                elevator_cmd_rad=r.elevator_cmd_rad,
                ref_depth_m=r.ref_depth_m,
                ref_pitch_rad=r.ref_pitch_rad,
                ref_pitch_rate_radps=r.ref_pitch_rate_radps,
                s=r.s,
                a1=a1,
                a2=a2,
                b=b,
                pred_error=r.pred_error,
                integral=r.integral,
                saturated=r.saturated,
                switching_saturated=r.switching_saturated,
                estimator_frozen=r.estimator_frozen,
                fallback=r.fallback,
                law_scale=r.law_scale,
                drift_mps=r.drift_mps,
                safe=False,
            )
        return st

    # -- identifier lifecycle ------------------------------------------------------------------
    def _tune_identifier(self, ident: RlsIdentifier, dt_s: float) -> None:
        """The identifier's tuning for period ``dt_s`` from the configuration."""
        ic = self.cfg.identifier
        ident.set_tuning(
            forgetting=math.exp(-dt_s / ic.memory_s),
            dead_zone=ic.dead_zone_radps,
            trace_max=ic.trace_max,
            b_min=dt_s * ic.beta_min_radps2,
        )

    @staticmethod
    def _id_size(cfg: ControlConfig) -> int:
        """Parameters of the regression: ``[A11, A12, B1 (, c_w) (, d)]``."""
        ic = cfg.identifier
        return 3 + int(ic.heave_regressor) + int(ic.estimate_bias)

    def _new_identifier(self, nominal: DiscreteModel) -> RlsIdentifier:
        ic = self.cfg.identifier
        dt_s = nominal.dt_s
        prior: tuple[float, ...] = nominal.row + (0.0,) * (self._id_size(self.cfg) - 3)
        self._id_dt_s = dt_s
        self._id_speed_mps = self._nom_key[0] if self._nom_key is not None else NAN
        return RlsIdentifier(
            prior,
            forgetting=math.exp(-dt_s / ic.memory_s),
            dead_zone=ic.dead_zone_radps,
            p0=ic.p0,
            trace_max=ic.trace_max,
            b_index=2,
            b_sign=-1.0 if nominal.b1 < 0.0 else 1.0,
            b_min=dt_s * ic.beta_min_radps2,
        )

    def _rescale_identifier(self, ident: RlsIdentifier, dt_s: float) -> None:
        """The tick period changed: carry the estimate over through the continuous model."""
        old = self._id_dt_s
        p = ident.p
        new = DiscreteModel(p[0], p[1], p[2], old).resampled(dt_s)
        rest = tuple(v * dt_s / old for v in p[3:])
        ident.set_estimate(new.row + rest)
        self._tune_identifier(ident, dt_s)
        self._id_dt_s = dt_s
        self._prev = None

    def _reschedule_identifier(self, ident: RlsIdentifier, speed_mps: float) -> None:
        """The speed changed: carry the estimate to the new speed as the model scales.

        ``alpha_q ~ u0`` and ``beta ~ u0^2`` (``alpha_th`` does not depend on it), so the
        estimate keeps what it learnt about the plant (its ratio to the nominal model)
        instead of applying a 1.5 m/s fin effectiveness at 2 m/s. The covariance is kept.
        """
        r = speed_mps / self._id_speed_mps
        p = ident.p
        t = self._id_dt_s
        c = DiscreteModel(p[0], p[1], p[2], t).continuous()
        moved = DiscreteModel.from_continuous(
            ContinuousParams(c.alpha_q * r, c.alpha_th, c.beta * r * r), t
        )
        ident.set_estimate(moved.row + tuple(p[3:]))
        self._id_speed_mps = speed_mps

    def _judge_health(self, e_id: float, e_nom: float, dt_s: float) -> bool:
        """Identifier health from the two models' one-step pitch-rate errors; True = fallback.

        ``J = EWMA(e^2)`` over ``health_window_s`` for the identified and the nominal model on
        the same samples. Diverged: ``J_id > fallback_ratio * J_nom + g^2`` (``g`` the dead
        zone: the noise floor) for ``fallback_after_s`` -- the law then uses the nominal
        model and the identifier restarts from it. Back: ``J_id < reengage_ratio * J_nom +
        g^2`` for ``reengage_after_s`` (``reengage_ratio < fallback_ratio``: hysteresis).
        """
        ic = self.cfg.identifier
        h = self._health
        if ic.health_window_s <= 0.0 or not (math.isfinite(e_id) and math.isfinite(e_nom)):
            return h.fallback
        a = 1.0 - math.exp(-dt_s / ic.health_window_s)
        if h.j_id != h.j_id:  # NaN: first sample
            h.j_id, h.j_nom = e_id * e_id, e_nom * e_nom
        else:
            h.j_id += a * (e_id * e_id - h.j_id)
            h.j_nom += a * (e_nom * e_nom - h.j_nom)
        floor = ic.dead_zone_radps * ic.dead_zone_radps
        if not h.fallback:
            h.bad_s = h.bad_s + dt_s if h.j_id > ic.fallback_ratio * h.j_nom + floor else 0.0
            if h.bad_s >= ic.fallback_after_s:
                h.fallback, h.bad_s, h.good_s = True, 0.0, 0.0
                h.fallbacks += 1
                self.identifier = None  # restarted from the nominal model on the next tick
                h.j_id = h.j_nom
        else:
            h.good_s = h.good_s + dt_s if h.j_id < ic.reengage_ratio * h.j_nom + floor else 0.0
            if h.good_s >= ic.reengage_after_s:
                h.fallback, h.good_s = False, 0.0
        return h.fallback

    def _judge_restart(
        self, ident: RlsIdentifier, eps: float, phi: tuple[float, ...], dt_s: float
    ) -> None:
        """Covariance restart when the a-priori error is persistently explained by a regressor.

        A converged RLS leaves ``eps`` uncorrelated with its regressors over its memory; an
        estimate left behind by a plant change does not: its error is a fixed combination of
        ``q, theta, u`` (``eps = phi^T (p_true - p_hat)``), so it correlates with them while
        it lasts. Over ``restart_window_s`` (EWMA) the normalised correlation
        ``r_i = E[eps phi_i] / sqrt(E[eps^2] E[phi_i^2])`` of each of ``q, theta, u``; when
        ``max |r_i| > restart_correlation`` for ``restart_after_s`` with the mean-square
        error above twice the dead zone squared, ``P = restart_p*I`` (the estimate kept), so
        the next seconds of data re-learn the row instead of creeping toward it through the
        old information. No new restart for ``memory_s`` after one, nor in a new
        identifier's first ``memory_s`` (it is learning from its prior at ``P = p0``).
        """
        ic = self.cfg.identifier
        h = self._health
        if ic.restart_correlation <= 0.0 or not math.isfinite(eps):
            return
        a = 1.0 - math.exp(-dt_s / ic.restart_window_s)
        h.s_ee += a * (eps * eps - h.s_ee)
        r_max = 0.0
        for i in range(3):
            f = phi[i]
            h.s_ep[i] += a * (eps * f - h.s_ep[i])
            h.s_pp[i] += a * (f * f - h.s_pp[i])
            den = h.s_ee * h.s_pp[i]
            if den > 0.0:
                r = abs(h.s_ep[i]) / math.sqrt(den)
                r_max = r if r > r_max else r_max
        h.correlation = r_max
        if h.holdoff_s > 0.0:
            h.holdoff_s -= dt_s
            h.biased_s = 0.0
            return
        floor = 2.0 * ic.dead_zone_radps * ic.dead_zone_radps
        biased = r_max > ic.restart_correlation and h.s_ee > floor
        h.biased_s = h.biased_s + dt_s if biased else 0.0
        if h.biased_s >= ic.restart_after_s:
            ident.restart_covariance(ic.restart_p)
            h.restarts += 1
            h.biased_s = 0.0
            h.holdoff_s = ic.memory_s

    # -- stages of a tick ----------------------------------------------------------------------
    def _period(self, dt_s: float) -> _PeriodGains:
        """The period's constants (cached; see :class:`_PeriodGains`)."""
        pg = self._gains
        if pg is not None and pg.dt_s == dt_s:
            return pg
        cfg = self.cfg
        decay, share = fin_lag_weights(dt_s, cfg.identifier.fin_tau_s)
        gc = cfg.governor
        pitch_lim = NAN
        if gc.hold_authority_fraction <= 0.0:
            pitch_lim = self._pitch_limit(math.inf, math.inf)
        pg = self._gains = _PeriodGains(
            dt_s=dt_s,
            switching_gain=self._switching_gain(dt_s),
            fin_decay=decay,
            fin_share=share,
            alpha_lim=cfg.identifier.alpha_abs_max_per_s2 * dt_s,
            pitch_lim=pitch_lim,
        )
        return pg

    def _schedule(self, speed_mps: float | None, dt_s: float) -> tuple[float, DiscreteModel]:
        """``(u0, nominal model)`` for this tick: the model speed and the REMUS model at it."""
        u0 = model_speed(self.cfg.vehicle, speed_mps)
        key = (u0, dt_s)
        if key != self._nom_key:
            self._nom = DiscreteModel.from_continuous(nominal_params(self.cfg.vehicle, u0), dt_s)
            self._nom_key = key
        return u0, self._nom

    def _fin_mean(self, u_cmd: float, pg: _PeriodGains) -> float:
        """Mean stern-plane angle over the last period, through the servo's first-order lag.

        ``fin_tau_s`` (0 = the command acts at once): ``u_eff = a*f + (1 - a)*u_cmd``.
        The identifier regresses on it; the pitch observer predicts with it.
        """
        if self.cfg.identifier.fin_tau_s <= 0.0:
            return u_cmd
        f = self._fin_hat if math.isfinite(self._fin_hat) else u_cmd
        self._fin_hat, mean = fin_mean_step(f, u_cmd, pg.fin_decay, pg.fin_share)
        return mean

    def _identify(
        self, nom: DiscreteModel, q: float, th: float, u_fin: float, pg: _PeriodGains
    ) -> tuple[DiscreteModel, float, float, bool, bool]:
        """The model the law uses: ``(model, d, pred_error, updated, fallback)``.

        One RLS step on the pitch-rate regression (raw samples, the fin the plant had).
        Adaptive: then the guard -- an estimate implying ``|alpha| > alpha_abs_max`` (or a
        non-finite bias) is not used, the nominal model is (``fallback``). Fixed: the
        nominal model; the identifier runs all the same, as the authority monitor's
        evidence of a weak fin (its ``B1`` rescales the law only through a ``degraded``
        verdict, :meth:`_scaled`). ``d`` is the estimated pitch-rate bias per tick (0 if
        none).
        """
        t = nom.dt_s
        ident = self.identifier
        if ident is None:
            ident = self.identifier = self._new_identifier(nom)
            # a fresh identifier learns from its prior at P = p0: no restart for memory_s
            self._health.holdoff_s = self.cfg.identifier.memory_s
        elif abs(t - self._id_dt_s) > 0.05 * self._id_dt_s:
            self._rescale_identifier(ident, t)
        u0 = self._nom_key[0] if self._nom_key is not None else NAN
        if abs(u0 - self._id_speed_mps) > 0.01 * self._id_speed_mps:
            self._reschedule_identifier(ident, u0)
        pred_error = NAN
        updated = False
        prev = self._prev
        healthy = True
        ic = self.cfg.identifier
        if prev is not None:
            phi: tuple[float, ...] = (prev[0], prev[1], u_fin)
            if ic.heave_regressor:
                phi += (self._w_heave,)  # the previous tick's heave, paired with prev
            if ic.estimate_bias:
                phi += (1.0,)
            updated = ident.update(phi, q)
            pred_error = ident.pred_error
            self._judge_restart(ident, pred_error, phi, t)
            e_nom = q - (nom.a11 * prev[0] + nom.a12 * prev[1] + nom.b1 * u_fin)
            healthy = not self._judge_health(pred_error, e_nom, t)
        self._prev = (q, th)  # the identifier's next regressor: raw samples
        self._c_heave = 0.0
        if not self.adaptive:  # the law flies the nominal model; the estimate is evidence
            return nom, 0.0, pred_error, updated, False
        if not healthy:
            return nom, 0.0, pred_error, updated, True
        p = ident.p
        a11, a12, b1 = p[0], p[1], p[2]
        d = p[-1] if ic.estimate_bias else 0.0
        if self._beyond_bound(a11, a12, b1, d, pg.alpha_lim, t):
            return nom, 0.0, pred_error, updated, True
        if ic.heave_regressor:
            self._c_heave = p[3]
        return DiscreteModel(a11, a12, b1, t), d, pred_error, updated, False

    def _beyond_bound(
        self, a11: float, a12: float, b1: float, d: float, lim_a: float, dt_s: float
    ) -> bool:
        """The ``|alpha| <= alpha_abs_max`` guard, with hysteresis: True = use nominal.

        Out as soon as an estimate leaves the bound (or the bias is not finite); back only
        once every estimate has stayed within 0.9 of it for ``reengage_after_s``, so an
        estimate hovering at the bound does not switch the law's model tick by tick.
        """
        h = self._health
        if not (
            abs(a11 - 1.0) <= lim_a
            and abs(a12) <= lim_a
            and abs(b1) <= lim_a
            and math.isfinite(d)
            and abs(d) <= lim_a
        ):
            h.bound_out, h.bound_in_s = True, 0.0
        elif h.bound_out:
            lim = 0.9 * lim_a
            inside = abs(a11 - 1.0) <= lim and abs(a12) <= lim and abs(b1) <= lim
            h.bound_in_s = h.bound_in_s + dt_s if inside and abs(d) <= lim else 0.0
            if h.bound_in_s >= self.cfg.identifier.reengage_after_s - 0.5 * dt_s:  # round-off
                h.bound_out = False
        return h.bound_out

    def _heave(self, dt_s: float) -> float:
        """The heave regressor's update (called only with ``identifier.heave_regressor``
        on); returns the law's pitch-rate term ``c_w w_h`` for this tick (0 on nominal).

        ``w`` is not measured: the depth observer's vertical velocity ``w_b + 2 w nu`` (the
        drift estimate plus the part of the depth change the kinematics ``-u0 sin(theta)``
        do not explain), low-passed at ``heave_bandwidth_radps`` against the pressure
        noise. It carries the current too (``w_b``), which the coefficient then also
        absorbs as a constant moment.
        """
        a = 1.0 - math.exp(-self.cfg.identifier.heave_bandwidth_radps * dt_s)
        self._w_heave += a * (self.observer.w_obs - self._w_heave)
        return self._c_heave * self._w_heave

    def _learn_cruise_drift(
        self, z: float, target_depth_m: float, u0: float, pg: _PeriodGains
    ) -> None:
        """Cruise drift learning (:meth:`StateObserver.learn_drift`) from the governor's
        pull-ahead, at the reference's pitch limit (``theta_max`` unless it depends on
        the model)."""
        obs = self.observer
        # without the feed-forward w_b would not reach the reference: nothing to learn into
        if not obs.learns_drift:
            return
        lead = self.governor.pull_ahead(z, target_depth_m)
        lim = pg.pitch_lim if pg.pitch_lim == pg.pitch_lim else self.cfg.governor.theta_max_rad
        obs.learn_drift(lead, u0, lim, pg.dt_s)

    def _reference(
        self,
        target_depth_m: float,
        x: tuple[float, float, float],
        model: DiscreteModel,
        u0: float,
        w_b: float,
        pg: _PeriodGains,
    ) -> tuple[Reference, Reference, float]:
        """``(r(k), r(k+1), pitch limit)`` from the governor, limited by the model's authority.

        ``x = (q, theta, z)`` as the law sees them (seeds a bumpless start). The pitch
        acceleration of the reference is capped at a share of the model's fin authority,
        its pitch at what that authority can hold against the restoring moment (if on),
        less the tracking margin.
        """
        gov = self.governor
        q, th, z = x
        if not gov.started:
            gov.start(z, th, q)
            self._xi = 0.0
        gov.leash(z, target_depth_m)
        now = Reference(gov.q_radps, gov.theta_rad, gov.z_m)
        t = model.dt_s
        gc = self.cfg.governor
        acc_lim = math.inf
        authority = abs(model.b1) / t * self.cfg.law.elevator_limit_rad  # |beta|*limit, rad/s^2
        if gc.fin_authority_fraction > 0.0:
            acc_lim = gc.fin_authority_fraction * authority
        pitch_lim = pg.pitch_lim
        if pitch_lim != pitch_lim:  # NaN: the limit depends on the model (hold authority)
            pitch_lim = self._pitch_limit(authority, -model.a12 / t)
        nxt = gov.advance(target_depth_m, u0, t, w_b, acc_lim, pitch_lim, z - now.z_m)
        return now, nxt, pitch_lim

    def _pitch_limit(self, authority: float, restoring: float) -> float:
        """The reference's pitch limit: ``theta_max``, capped where the model's fin
        (``authority`` = ``|beta|*limit``) cannot hold it against the restoring moment
        (``-alpha_th``, if ``hold_authority_fraction`` is on), less the tracking margin."""
        gc = self.cfg.governor
        pitch_lim = gc.theta_max_rad
        if gc.hold_authority_fraction > 0.0:
            hold = gc.hold_authority_fraction * authority
            if restoring > hold:
                pitch_lim = min(pitch_lim, math.asin(hold / restoring))
        if gc.tracking_margin_rad > 0.0 and gc.sine_kinematics:  # theta_r within lim - margin
            pitch_lim = max(0.01, pitch_lim - gc.tracking_margin_rad)
        elif gc.tracking_margin_rad > 0.0:  # the reference stays inside sin(lim) - margin
            pitch_lim = math.asin(max(0.01, math.sin(pitch_lim) - gc.tracking_margin_rad))
        return pitch_lim

    def _surface(self, speed_mps: float, dt_s: float) -> tuple[float, ...]:
        key = (speed_mps, dt_s)
        if key != self._surface_key:
            sc = self.cfg.surface
            if sc.design == "paper":
                self._g = PAPER_G
            else:
                n = 3 if sc.integral else 2
                # a lower fin limit than the poles were tuned for: a slower surface
                ref = sc.authority_reference_rad
                lim = self.cfg.law.elevator_limit_rad
                c = (lim / ref) ** 0.25 if 0.0 < lim < ref else 1.0
                poles = tuple(math.exp(c * p * dt_s) for p in sc.sliding_poles_per_s[:n])
                self._g = design_surface_fast(poles, speed_mps, dt_s)
            self._surface_key = key
        return self._g

    def _pitch_demand(
        self,
        g: tuple[float, ...],
        thr: float,
        thr_next: float,
        ez: float,
        xi: float,
        pitch_lim: float,
    ) -> tuple[tuple[float, ...], float, float, float]:
        """The surface with its implied pitch bounded: ``(g, theta_ref, theta_ref_next, dir)``.

        ``s = g1 (q - q_r) + g2 (theta - theta_d)`` with
        ``theta_d = theta_r - (g3 (z - z_r) + g4 xi)/g2``: the pitch the surface asks for
        (0.6 rad per metre of depth error). ``theta_d`` is clamped to the reference's
        pitch limit ``sin(pitch_lim)`` (or ``|theta_r|`` while the reference is still
        outside it, after a start mid-manoeuvre); while clamped, the surface is
        ``g1 (q - q_r) + g2 (theta - theta_c)`` (``g3 = g4 = 0``, ``theta_c`` fixed),
        continuous with the linear one at the bound. ``dir`` is +1/-1 when clamped
        high/low (0 otherwise).
        """
        if not self.cfg.surface.pitch_demand_limit or len(g) < 3 or g[1] <= 0.0:
            return g, thr, thr_next, 0.0
        lim = max(pitch_lim if self.cfg.governor.sine_kinematics else math.sin(pitch_lim), abs(thr))
        depth_part = g[2] * ez + (g[3] * xi if len(g) > 3 else 0.0)
        th_d = thr - depth_part / g[1]
        if th_d > lim:
            return (g[0], g[1], 0.0, 0.0), lim, lim, 1.0
        if th_d < -lim:
            return (g[0], g[1], 0.0, 0.0), -lim, -lim, -1.0
        return g, thr, thr_next, 0.0

    def _switching_gain(self, dt_s: float) -> float:
        """``K`` for this period: the configured ``K`` holds at ``gain_reference_hz``.

        At another rate the in-layer contraction per second is kept:
        ``1 - K_T/Delta = (1 - K/Delta)^(T*f_ref)`` (for ``K/Delta < 1``), so 10, 20 and
        50 Hz see the same reaching dynamics and the same noise gain.
        """
        law = self.cfg.law
        k, delta, f_ref = law.switching_gain_radps, law.boundary_layer_radps, law.gain_reference_hz
        ratio = k / delta
        if f_ref <= 0.0 or ratio >= 1.0:
            return k
        return delta * (1.0 - (1.0 - ratio) ** (dt_s * f_ref))

    def _limit(self, u_raw: float) -> tuple[float, bool]:
        """The stern-plane clamp: ``(u, saturated)``."""
        u = clamp(u_raw, self.cfg.law.elevator_limit_rad)
        return u, u != u_raw

    def _integrate(
        self,
        g: tuple[float, ...],
        model: DiscreteModel,
        ez: float,
        xi: float,
        u_raw: float,
        saturated: bool,
        clamp_dir: float,
        ref_pitch_rate_radps: float,
    ) -> None:
        """Depth-error integral, with conditional integration (anti-windup).

        Only within ``integral_zone_m`` of the reference and while the reference pitch
        rate is below ``integral_max_ref_pitch_rate_radps`` (a steady dive or the hold: the
        depth lag of a pitch-over or a pull-out is the heave the model leaves out, gone
        once the pitch is steady, and integrated it came back as an undershoot after the
        arrival); not while the fin is saturated in the direction the integral would push
        it (``d u / d xi = -(K/Delta) g4/alpha`` inside the layer), nor while the pitch
        demand is clamped and the integral would push it further.
        """
        sc = self.cfg.surface
        if abs(ez) < sc.integral_zone_m and (
            abs(ref_pitch_rate_radps) <= sc.integral_max_ref_pitch_rate_radps
        ):
            new_xi = clamp(xi + model.dt_s * ez, sc.integral_limit_ms)
            push = -(new_xi - xi) * g[3] / (g[0] * model.b1)
            wound = clamp_dir != 0.0 and (new_xi - xi) * g[3] * clamp_dir < 0.0
            if not (saturated and push * u_raw > 0.0) and not wound:
                self._xi = new_xi

    def _safe(self, reason_fallback: bool = False) -> float:
        """The safe elevator for a tick the law cannot run; the estimators restart.

        The authority monitor is told of the gap (its n-step history must not span the
        tick it did not see) and the next tick's evidence has no law ``s`` or saturation
        (the law did not run: the last record is dropped once the status is taken).
        """
        self._prev = None
        self._fin_hat = NAN
        self.observer.gap()
        self.authority.gap()
        u = self.cfg.law.safe_elevator_rad
        old = self.status()
        self._record = None
        self._status = ControlStatus(
            controller=self.name,
            elevator_cmd_rad=u,
            ref_depth_m=old.ref_depth_m,
            ref_pitch_rad=old.ref_pitch_rad,
            ref_pitch_rate_radps=old.ref_pitch_rate_radps,
            a1=old.a1,
            a2=old.a2,
            b=old.b,
            integral=self._xi,
            estimator_frozen=True,
            fallback=reason_fallback,
            safe=True,
        )
        return u

    def _check_authority(
        self,
        q: float,
        th: float,
        u_eff: float,
        model: DiscreteModel,
        nom: DiscreteModel,
        dt_s: float,
    ) -> None:
        """Feed the authority monitor (``self.authority``) this tick's evidence.

        What it expects (:class:`~autopilot.control.authority.AuthoritySample`): the raw
        measured ``q, theta`` (not the observer's), ``u_eff`` the lagged mean fin the
        identifier regresses on, the row of the model the law uses this tick (identified,
        or nominal on a fallback), the nominal ``B1`` at the measured speed, the
        identifier's ``P_bb`` and ``p0`` (NaN without one), and the law's saturation and
        ``s`` from the previous tick (none after a safe tick).

        The identified fin effectiveness is the running identifier's ``B1`` (smc runs one
        as evidence only; asmc's is the law's own unless it fell back), so a weak fin is
        found whichever model the law flies; :meth:`_scaled` applies the verdict.
        """
        if not self.cfg.authority.enabled:
            return
        ident = self.identifier
        last = self._record
        # the row the response test predicts with: the law's model for asmc, the
        # identifier's (evidence only) for smc, whose law flies the nominal one
        row = ident.p if ident is not None and not self.adaptive else model.row
        self.authority.observe(
            q,
            th,
            u_eff,
            row[0],
            row[1],
            ident.p[2] if ident is not None else nom.b1,
            nom.b1,
            ident.cov[2][2] if ident is not None else NAN,
            ident.p0 if ident is not None else NAN,
            last.saturated if last is not None else False,
            last.s if last is not None else NAN,
            dt_s,
            nom.a12,
            self.cfg.law.elevator_limit_rad,
        )

    def _scaled(self, model: DiscreteModel, fallback: bool) -> DiscreteModel:
        """The law's model with a ``degraded`` fin's ``B1`` rescaled (issue 12).

        A law flying the nominal model (smc; asmc on an identifier fallback) multiplies its
        ``B1`` by the monitor's ``law_scale`` while the monitor says ``degraded``: the
        equivalent control, the switching term and the governor's authority limits then
        plan with the weak fin. asmc's identified ``B1`` already is the weak fin's (the
        monitor's verdict is built from it), so it is not scaled again.
        """
        ac = self.cfg.authority
        if (self.adaptive and not fallback) or not (ac.enabled and ac.rescale_law):
            return model
        st = self.authority.status()
        if st.health != "degraded":
            return model
        return DiscreteModel(model.a11, model.a12, model.b1 * st.law_scale, model.dt_s)

    def _floored(self, model: DiscreteModel, nom: DiscreteModel, fallback: bool) -> DiscreteModel:
        """The adaptive law's model with ``|B1|`` at least ``law_b_floor_fraction`` of nominal.

        The identified ``b`` is the effective one of a regression without the heave: on slow,
        heave-coupled plants the Munk moment answers a pitch change within a tick and the
        estimate reads the fin as a third of nominal (down to the identifier's own
        ``beta_min`` floor), so a law dividing by it has three times the gain the plant
        needs and limit-cycles fin stop to fin stop. A fin that weak is not believed
        without the authority monitor's evidence: while it says ``ok`` the law flies at
        least the floor; once it confirms a weak fin (``degraded``, or ``lost``) the estimate
        is flown as it is. Only the law's model: the identifier, its status and the
        authority monitor keep the estimate. A law flying the nominal model (smc, a
        fallback) is not touched.
        """
        frac = self.cfg.identifier.law_b_floor_fraction
        if not self.adaptive or fallback or frac <= 0.0 or abs(model.b1) >= frac * abs(nom.b1):
            return model
        if not self.authority.ok:
            return model
        return DiscreteModel(model.a11, model.a12, frac * nom.b1, model.dt_s)

    # -- the tick ------------------------------------------------------------------------------
    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        """Elevator command (rad) for this tick; see the class docstring for the stages."""
        if not finite_inputs(meas, target_depth_m, dt_s):
            return self._safe()
        cfg = self.cfg
        pg = self._period(dt_s)
        u0, nom = self._schedule(meas.speed_mps, dt_s)
        u_fin = self._fin_mean(meas.elevator_applied_rad, pg)
        model, d, pred_error, updated, fallback = self._identify(
            nom, meas.pitch_rate_radps, meas.pitch_rad, u_fin, pg
        )
        self._check_authority(meas.pitch_rate_radps, meas.pitch_rad, u_fin, model, nom, dt_s)
        model = self._scaled(model, fallback)
        law_model = self._floored(model, nom, fallback)
        # from here on the law's model; the status reports the estimate (``model``)
        # observers: the law sees q_hat, theta_hat (on the model just chosen) and z_hat
        obs = self.observer
        q, th = obs.pitch(meas.pitch_rate_radps, meas.pitch_rad, law_model, u_fin, dt_s)
        g = self._surface(u0, dt_s)
        z = obs.depth(meas.depth_m, u0, dt_s)
        if cfg.identifier.heave_regressor:
            d += self._heave(dt_s)
        obs.theta_seen = th
        self._learn_cruise_drift(z, target_depth_m, u0, pg)
        w_b = obs.w_b if self.observer_cfg.feedforward else 0.0
        ref, nxt, pitch_lim = self._reference(target_depth_m, (q, th, z), law_model, u0, w_b, pg)
        use_xi = cfg.surface.integral and cfg.surface.design == "poles"
        xi = self._xi if use_xi else 0.0
        ez = z - ref.z_m
        g_law, th_ref, th_ref_next, clamp_dir = self._pitch_demand(
            g, ref.theta_rad, nxt.theta_rad, ez, xi, pitch_lim
        )
        law = cfg.law
        res = sliding_law(
            g_law,
            (law_model.a11, law_model.a12, law_model.b1, d),
            u0,
            dt_s,
            (q, th, z, xi),
            (ref.q_radps, th_ref, ref.z_m),
            (nxt.q_radps, th_ref_next, nxt.z_m),
            pg.switching_gain,
            law.boundary_layer_radps,
            dt_s * w_b,
            cfg.governor.sine_kinematics,
        )
        if res is None:
            return self._safe()
        u_raw, s, _u_eq, sw = res
        u, saturated = self._limit(u_raw)
        if use_xi:
            self._integrate(g, law_model, ez, xi, u_raw, saturated, clamp_dir, ref.q_radps)
        self._status = None  # built from the record on demand (status())
        self._record = _StepRecord(
            elevator_cmd_rad=u,
            ref_depth_m=ref.z_m,
            ref_pitch_rad=ref.theta_rad,
            ref_pitch_rate_radps=ref.q_radps,
            s=s,
            model=model,
            pred_error=pred_error,
            integral=self._xi,
            saturated=saturated,
            switching_saturated=abs(sw) >= 1.0,
            estimator_frozen=self.adaptive and not updated,
            fallback=fallback,
            law_scale=law_model.b1 / nom.b1 if nom.b1 != 0.0 else NAN,
            drift_mps=w_b if self.observer_cfg.enabled else NAN,
        )
        return u
