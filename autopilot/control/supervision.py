"""The identifier's supervision: the online RLS identifier, kept fit to fly.

One block of the sliding-mode controller (its section is
:class:`~autopilot.control.identifier.IdentifierConfig`), around
:class:`~autopilot.control.identifier.RlsIdentifier`: a new identifier from the nominal
prior, its estimate carried over a change of tick period (rescale) or speed (reschedule),
a restart on demand; health (the identified model's one-step error against the nominal
model's: a diverged identifier falls back to the nominal model and restarts from it); a
covariance restart when the error stays correlated with a regressor; the ``|alpha| <=
alpha_abs_max`` guard on the model the law uses; the heave regressor's low-pass. Pure:
:meth:`IdentifierSupervisor.reset` forgets everything, :meth:`IdentifierSupervisor.status`
is a snapshot (docs/control.md section 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.identifier import IdentifierConfig, RlsIdentifier
from autopilot.control.model import ContinuousParams, DiscreteModel
from autopilot.control.types import NAN


@dataclass(slots=True)
class Health:
    """The identifier's health monitor (see :meth:`IdentifierSupervisor._judge_health`)."""

    j_id: float = NAN  # mean-square one-step error of the identified model, (rad/s)^2
    j_nom: float = NAN  # the same for the nominal model on the same samples
    bad_s: float = 0.0  # how long the identified model has been judged diverged
    good_s: float = 0.0  # how long, in fallback, it has been judged back
    fallback: bool = False
    fallbacks: int = 0  # divergences detected since reset()
    # covariance restart (see IdentifierSupervisor._judge_restart)
    s_ep: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # EWMA eps*phi_i
    s_pp: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # EWMA phi_i^2
    s_ee: float = 0.0  # EWMA eps^2 on the restart window
    biased_s: float = 0.0  # how long the error has been correlated with a regressor
    holdoff_s: float = 0.0  # no new restart before this has run down
    restarts: int = 0  # covariance restarts since reset()
    correlation: float = 0.0  # the last max_i |corr(eps, phi_i)|
    bound_out: bool = False  # the |alpha| guard holds the nominal model
    bound_in_s: float = 0.0  # how long the estimate has been back inside 0.9 of the bound


@dataclass(frozen=True)
class SupervisionStatus:
    """The supervision's verdicts after its last step."""

    running: bool  # an identifier exists (else the next step starts one from the prior)
    fallback: bool  # the health monitor holds the nominal model
    fallbacks: int  # divergences detected since reset()
    restarts: int  # covariance restarts since reset()
    correlation: float  # the last max_i |corr(eps, phi_i)|
    bound_out: bool  # the |alpha| guard holds the nominal model
    j_id: float  # mean-square one-step error of the identified model, (rad/s)^2
    j_nom: float  # the same for the nominal model


class IdentifierSupervisor:
    """The identifier and its supervision for one controller.

    ``adaptive``: the law flies the identified model (asmc); otherwise (smc) the
    identifier runs as evidence only (the authority monitor's) and :meth:`identify`
    returns the nominal model.
    """

    def __init__(self, cfg: IdentifierConfig, adaptive: bool) -> None:
        self.cfg = cfg
        self.adaptive = adaptive
        self.reset()

    def reset(self) -> None:
        """Forget the identifier, its health and the regressors."""
        self.identifier: RlsIdentifier | None = None
        self._id_dt_s = NAN
        self._id_speed_mps = NAN
        self.health = Health()
        self._prev: tuple[float, float] | None = None
        self._w_heave = 0.0  # the heave regressor: low-passed observer vertical velocity (m/s)
        self._c_heave = 0.0  # the model's heave coefficient in use (rad/s per m/s, per tick)

    def restart(self) -> None:
        """Restart the identifier from the nominal prior (the heave low-pass is kept)."""
        self.identifier = None
        self.health = Health()
        self._prev = None

    def gap(self) -> None:
        """A tick without a sample: the next regression does not span it."""
        self._prev = None

    def reconfigure(self, cfg: IdentifierConfig) -> None:
        """New tuning live; the estimate and covariance are kept (a regression of another
        shape restarts from the prior)."""
        self.cfg = cfg
        ident = self.identifier
        if ident is not None:
            if ident.n != self._id_size(cfg):
                self.identifier = None  # regression changed shape: restart it from the prior
            else:
                self._tune_identifier(ident, self._id_dt_s)

    def status(self) -> SupervisionStatus:
        """The verdicts now."""
        h = self.health
        return SupervisionStatus(
            running=self.identifier is not None,
            fallback=h.fallback,
            fallbacks=h.fallbacks,
            restarts=h.restarts,
            correlation=h.correlation,
            bound_out=h.bound_out,
            j_id=h.j_id,
            j_nom=h.j_nom,
        )

    def _tune_identifier(self, ident: RlsIdentifier, dt_s: float) -> None:
        """The identifier's tuning for period ``dt_s`` from the configuration."""
        ic = self.cfg
        ident.set_tuning(
            forgetting=math.exp(-dt_s / ic.memory_s),
            dead_zone=ic.dead_zone_radps,
            trace_max=ic.trace_max,
            b_min=dt_s * ic.beta_min_radps2,
        )

    @staticmethod
    def _id_size(cfg: IdentifierConfig) -> int:
        """Parameters of the regression: ``[A11, A12, B1 (, c_w) (, d)]``."""
        ic = cfg
        return 3 + int(ic.heave_regressor) + int(ic.estimate_bias)

    def _new_identifier(self, nominal: DiscreteModel, u0: float) -> RlsIdentifier:
        ic = self.cfg
        dt_s = nominal.dt_s
        prior: tuple[float, ...] = nominal.row + (0.0,) * (self._id_size(self.cfg) - 3)
        self._id_dt_s = dt_s
        self._id_speed_mps = u0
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
        ic = self.cfg
        h = self.health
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
        ic = self.cfg
        h = self.health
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

    def identify(
        self, nom: DiscreteModel, u0: float, q: float, th: float, u_fin: float
    ) -> tuple[DiscreteModel, float, float, bool, bool]:
        """The model the law uses: ``(model, d, pred_error, updated, fallback)``.

        One RLS step on the pitch-rate regression (raw samples, the fin the plant had).
        Adaptive: then the guard -- an estimate implying ``|alpha| > alpha_abs_max`` (or a
        non-finite bias) is not used, the nominal model is (``fallback``). Fixed: the
        nominal model; the identifier runs all the same, as the authority monitor's
        evidence of a weak fin (its ``B1`` rescales the law only through a ``degraded``
        verdict). ``d`` is the estimated pitch-rate bias per tick (0 if none).
        """
        t = nom.dt_s
        ident = self.identifier
        if ident is None:
            ident = self.identifier = self._new_identifier(nom, u0)
            # a fresh identifier learns from its prior at P = p0: no restart for memory_s
            self.health.holdoff_s = self.cfg.memory_s
        elif abs(t - self._id_dt_s) > 0.05 * self._id_dt_s:
            self._rescale_identifier(ident, t)
        if abs(u0 - self._id_speed_mps) > 0.01 * self._id_speed_mps:
            self._reschedule_identifier(ident, u0)
        pred_error = NAN
        updated = False
        prev = self._prev
        healthy = True
        ic = self.cfg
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
        if self.beyond_bound(a11, a12, b1, d, self.cfg.alpha_abs_max_per_s2 * t, t):
            return nom, 0.0, pred_error, updated, True
        if ic.heave_regressor:
            self._c_heave = p[3]
        return DiscreteModel(a11, a12, b1, t), d, pred_error, updated, False

    def beyond_bound(
        self, a11: float, a12: float, b1: float, d: float, lim_a: float, dt_s: float
    ) -> bool:
        """The ``|alpha| <= alpha_abs_max`` guard, with hysteresis: True = use nominal.

        Out as soon as an estimate leaves the bound (or the bias is not finite); back only
        once every estimate has stayed within 0.9 of it for ``reengage_after_s``, so an
        estimate hovering at the bound does not switch the law's model tick by tick.
        """
        h = self.health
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
            if h.bound_in_s >= self.cfg.reengage_after_s - 0.5 * dt_s:  # round-off
                h.bound_out = False
        return h.bound_out

    def heave(self, w_obs: float, dt_s: float) -> float:
        """The heave regressor's update (called only with ``identifier.heave_regressor``
        on); returns the law's pitch-rate term ``c_w w_h`` for this tick (0 on nominal).

        ``w`` is not measured: the depth observer's vertical velocity ``w_b + 2 w nu`` (the
        drift estimate plus the part of the depth change the kinematics ``-u0 sin(theta)``
        do not explain), low-passed at ``heave_bandwidth_radps`` against the pressure
        noise. It carries the current too (``w_b``), which the coefficient then also
        absorbs as a constant moment.
        """
        a = 1.0 - math.exp(-self.cfg.heave_bandwidth_radps * dt_s)
        self._w_heave += a * (w_obs - self._w_heave)
        return self._c_heave * self._w_heave
