"""The sliding-mode depth controller behind :class:`autopilot.control.types.Controller`.

:class:`SlidingModeController` -- the paper's discrete sliding-mode depth law with the
reference governor, the depth-error integral, a kinematic depth observer and a pitch
observer (:class:`~autopilot.control.observer.ObserverConfig`: the law sees estimated ``q,
theta, z``, not raw samples); ``adaptive=True`` ("asmc") rebuilds ``A0, B`` each tick from
the online identifier, ``adaptive=False`` ("smc") uses the fixed nominal REMUS model
(scheduled with the measured speed). The cascaded PID baseline lives in
:mod:`autopilot.control.pid`; :func:`autopilot.control.factory.make_controller` builds
either by name.

Pure: ``step(meas, target_depth_m, dt_s)`` -> elevator (rad), clamped and always finite;
any non-finite input gives the configured safe position and leaves the internal state
as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.authority import AuthorityMonitor
from autopilot.control.config import ControlConfig
from autopilot.control.design import design_gains
from autopilot.control.fin_authority import FinAuthority
from autopilot.control.governor import ReferenceGovernor
from autopilot.control.identifier import RlsIdentifier, fin_lag_weights, fin_mean_step
from autopilot.control.law import period_switching_gain, sliding_law
from autopilot.control.model import DiscreteModel, model_speed, nominal_params
from autopilot.control.observer import ObserverConfig, StateObserver
from autopilot.control.reference import ReferenceStage
from autopilot.control.supervision import IdentifierSupervisor
from autopilot.control.surface import SurfaceStage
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
    switching_gain: float  # K_T (see law.period_switching_gain)
    fin_decay: float  # exp(-T/tau)
    fin_share: float  # (tau/T)(1 - exp(-T/tau))


class SlidingModeController:
    """Discrete sliding-mode depth controller, adaptive (identifier) or fixed-model.

    It composes pure blocks, each with its own config section, ``reset()`` and (where it has
    state) ``status()``; one tick (:meth:`step`) runs them in order: :meth:`_schedule` (the
    model speed and the nominal model at it), :meth:`_fin_mean` (the mean fin over the last
    period), ``supervisor`` (the RLS step and the model the law uses,
    :class:`~autopilot.control.supervision.IdentifierSupervisor`), ``fin_authority`` (the
    authority monitor fed and its say on ``B1``), ``observer`` (the ``q, theta, z`` the law
    sees and the drift ``w_b``), ``reference`` (the governor), ``surface`` (``G`` and the
    bounded pitch demand), the law (:func:`~autopilot.control.law.sliding_law`),
    :meth:`_limit` (the fin clamp) and the surface's depth integral. The stages and their
    sections: docs/control.md section 7, "The tick in named stages".
    """

    def __init__(self, cfg: ControlConfig, adaptive: bool = True) -> None:
        cfg = design_gains(cfg)  # gains: model -> scaled to the vehicle's fin authority
        self.adaptive = adaptive
        self.name = "asmc" if adaptive else "smc"
        self.cfg = cfg
        self.governor = ReferenceGovernor(cfg.governor)
        self.reference = ReferenceStage(self.governor, cfg.governor, cfg.law.elevator_limit_rad)
        self.supervisor = IdentifierSupervisor(cfg.identifier, adaptive)
        self.authority = AuthorityMonitor(cfg.authority)
        self.fin_authority = FinAuthority(
            self.authority,
            cfg.authority,
            cfg.identifier.law_b_floor_fraction,
            cfg.law.elevator_limit_rad,
            adaptive,
        )
        self.observer = StateObserver(
            self.observer_cfg, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self.surface = SurfaceStage(
            cfg.surface, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self.reset()

    @property
    def observer_cfg(self) -> ObserverConfig:
        """This controller's observer setting: ``observer`` (asmc) or ``smc_observer`` (smc)."""
        return self.cfg.observer if self.adaptive else self.cfg.smc_observer

    # -- lifecycle -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget estimates, integral, reference and the last sample."""
        self.reference.reset()
        self.authority.reset()
        self.supervisor.reset()
        self._fin_hat = NAN
        self.observer.reset()
        self.surface.reset()
        self._nom_key: tuple[float, float] | None = None
        self._nom = DiscreteModel(1.0, 0.0, 0.0, NAN)
        self._status: ControlStatus | None = ControlStatus(
            controller=self.name, elevator_cmd_rad=self.cfg.law.safe_elevator_rad
        )
        self._record: _StepRecord | None = None
        self._gains: _PeriodGains | None = None

    def reset_identifier(self) -> None:
        """Restart the identifier from the nominal prior (the rest of the state is kept)."""
        self.supervisor.restart()

    def reconfigure(self, cfg: ControlConfig) -> None:
        """Apply new gains and limits live; estimates, covariance and integral are kept."""
        cfg = design_gains(cfg)
        self.cfg = cfg
        self.governor.reconfigure(cfg.governor)
        self.reference.reconfigure(cfg.governor, cfg.law.elevator_limit_rad)
        self.authority.reconfigure(cfg.authority)
        self.fin_authority.reconfigure(
            cfg.authority, cfg.identifier.law_b_floor_fraction, cfg.law.elevator_limit_rad
        )
        self.observer.reconfigure(
            self.observer_cfg, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self._nom_key = None
        self._gains = None
        self.surface.reconfigure(
            cfg.surface, cfg.law.elevator_limit_rad, cfg.governor.sine_kinematics
        )
        self.supervisor.reconfigure(cfg.identifier)

    @property
    def identifier(self) -> RlsIdentifier | None:
        """The running identifier (its supervision's; None until the next step starts one)."""
        return self.supervisor.identifier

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

    # -- stages of a tick ----------------------------------------------------------------------
    def _period(self, dt_s: float) -> _PeriodGains:
        """The period's constants (cached; see :class:`_PeriodGains`)."""
        pg = self._gains
        if pg is not None and pg.dt_s == dt_s:
            return pg
        cfg = self.cfg
        decay, share = fin_lag_weights(dt_s, cfg.identifier.fin_tau_s)
        pg = self._gains = _PeriodGains(
            dt_s=dt_s,
            switching_gain=period_switching_gain(cfg.law, dt_s),
            fin_decay=decay,
            fin_share=share,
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
        obs.learn_drift(lead, u0, self.reference.cruise_pitch_limit_rad, pg.dt_s)

    def _limit(self, u_raw: float) -> tuple[float, bool]:
        """The stern-plane clamp: ``(u, saturated)``."""
        u = clamp(u_raw, self.cfg.law.elevator_limit_rad)
        return u, u != u_raw

    def _safe(self, reason_fallback: bool = False) -> float:
        """The safe elevator for a tick the law cannot run; the estimators restart.

        The authority monitor is told of the gap (its n-step history must not span the
        tick it did not see) and the next tick's evidence has no law ``s`` or saturation
        (the law did not run: the last record is dropped once the status is taken).
        """
        self.supervisor.gap()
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
            integral=self.surface.xi,
            estimator_frozen=True,
            fallback=reason_fallback,
            safe=True,
        )
        return u

    # -- the tick ------------------------------------------------------------------------------
    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        """Elevator command (rad) for this tick; see the class docstring for the stages."""
        if not finite_inputs(meas, target_depth_m, dt_s):
            return self._safe()
        cfg = self.cfg
        pg = self._period(dt_s)
        u0, nom = self._schedule(meas.speed_mps, dt_s)
        u_fin = self._fin_mean(meas.elevator_applied_rad, pg)
        model, d, pred_error, updated, fallback = self.supervisor.identify(
            nom, u0, meas.pitch_rate_radps, meas.pitch_rad, u_fin
        )
        last = self._record
        fa = self.fin_authority
        fa.observe(
            meas.pitch_rate_radps,
            meas.pitch_rad,
            u_fin,
            model,
            nom,
            self.supervisor.identifier,
            last.saturated if last is not None else False,
            last.s if last is not None else NAN,
            dt_s,
        )
        model = fa.scaled(model, fallback)
        law_model = fa.floored(model, nom, fallback)
        # from here on the law's model; the status reports the estimate (``model``)
        # observers: the law sees q_hat, theta_hat (on the model just chosen) and z_hat
        obs = self.observer
        q, th = obs.pitch(meas.pitch_rate_radps, meas.pitch_rad, law_model, u_fin, dt_s)
        g = self.surface.gains(u0, dt_s)
        z = obs.depth(meas.depth_m, u0, dt_s)
        if cfg.identifier.heave_regressor:
            d += self.supervisor.heave(obs.w_obs, dt_s)
        obs.theta_seen = th
        self._learn_cruise_drift(z, target_depth_m, u0, pg)
        w_b = obs.w_b if self.observer_cfg.feedforward else 0.0
        ref, nxt, pitch_lim, started = self.reference.step(
            target_depth_m, (q, th, z), law_model, u0, w_b
        )
        if started:
            self.surface.xi = 0.0  # the integral restarts with the reference
        use_xi = self.surface.uses_integral
        xi = self.surface.xi if use_xi else 0.0
        ez = z - ref.z_m
        g_law, th_ref, th_ref_next, clamp_dir = self.surface.pitch_demand(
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
            self.surface.integrate(g, law_model, ez, xi, u_raw, saturated, clamp_dir, ref.q_radps)
        self._status = None  # built from the record on demand (status())
        self._record = _StepRecord(
            elevator_cmd_rad=u,
            ref_depth_m=ref.z_m,
            ref_pitch_rad=ref.theta_rad,
            ref_pitch_rate_radps=ref.q_radps,
            s=s,
            model=model,
            pred_error=pred_error,
            integral=self.surface.xi,
            saturated=saturated,
            switching_saturated=abs(sw) >= 1.0,
            estimator_frozen=self.adaptive and not updated,
            fallback=fallback,
            law_scale=law_model.b1 / nom.b1 if nom.b1 != 0.0 else NAN,
            drift_mps=w_b if self.observer_cfg.enabled else NAN,
        )
        return u
