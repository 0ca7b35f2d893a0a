"""Control-authority monitor: does the stern plane still move the vehicle?

Pure: ``step(sample, dt_s) -> AuthorityStatus``, no I/O, no clock; :meth:`reset`,
:meth:`status`. Three pieces of evidence, all on data the depth controller already has:

1. **Response test** (:mod:`autopilot.control.fin_response`; fast, decides ``lost``).
   Over ``n = response_horizon_s/T`` ticks the fin-free part of the pitch-rate change
   predicted by the model's row,
   ``y = q(k) - q(k-n) - sum_j [(A11 - 1) q(k-j) + A12 theta(k-j)]``, is regressed on what
   the *nominal* fin should add, ``x = B1_nom sum_j u(k-j+1)``, as ``y = kappa x + c + d t``
   over an exponential window (``response_memory_s``): ``kappa`` is the fin's
   effectiveness relative to the nominal model, ``c + d t`` absorbs what is slow over the
   window (a jammed plane's constant moment, buoyancy, the restoring and Munk moments
   building up in a pitch change). Its standard error ``sigma / sqrt(S_xx)`` (``S_xx``
   the fin energy left after the offset and trend, ``sigma`` the larger of the configured
   noise floor and the window's own residual) says how much the data can tell: with too
   little fin motion nothing is decided. ``lost`` when the upper bound
   ``kappa + n sigma_kappa`` stays below ``lost_effectiveness`` for ``lost_hold_s`` while
   ``|s| >= lost_s_min_radps`` (the law is losing its surface, so the fin is needed).
2. **Saturation with a growing sliding variable** (reported; a rule off by default):
   the law at its stop and ``|s|`` still growing means the fin does not do what the
   model says. It also happens to a healthy weak plane in a dive, so as a rule
   (``saturation_lost_s`` > 0) it needs ``|kappa| + std < lost_effectiveness`` too.
3. **The identifier's b** (slow, decides ``degraded``): ``B1_hat / B1_nom`` below
   ``degraded_effectiveness``, confirmed by the identifier
   (``P_bb <= confident_variance_fraction * p0``) or by lasting ``degraded_hold_s``: a
   weak plane that still acts. The law is then rescaled, not alarmed: ``law_scale`` is
   that ratio (clamped to ``[scale_min, 1]``), which a law flying the nominal model
   multiplies its ``B1`` by (the controller does it, ``rescale_law``); the adaptive law's
   identified ``B1`` already is the weak fin's.

``lost`` latches until :meth:`reset` (the service decides what to do with it);
``degraded`` has hysteresis: it ends once the estimate has been above
``degraded_exit_effectiveness`` for ``degraded_hold_s``. See docs/authority.md for the
reasoning, the parameters and the measured detection times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.fin_response import FinResponse
from autopilot.control.fin_stop import StopRun
from auv_common.settings import param

HEALTH_STATES = ("ok", "degraded", "lost", "no_authority")


@dataclass(frozen=True)
class AuthorityConfig:
    """Thresholds of the authority monitor (effectiveness is relative to the nominal fin)."""

    enabled: bool = param(True, mavlink="ENABLED", doc="run the stern-plane authority monitor")
    response_memory_s: float = param(
        1.0,
        mavlink="RESPO_MEMOR",
        lo=0.1,
        hi=30.0,
        unit="s",
        doc="window of the fin-response regression (exponential forgetting)",
    )
    response_horizon_s: float = param(
        0.3,
        mavlink="RESPO_HORIZ",
        lo=0.0,
        hi=2.0,
        unit="s",
        doc="the response is compared over this many seconds (q(k) - q(k-n)): the fin's "
        "pitch-rate change grows with it against the same two gyro samples' noise, but so "
        "does the unmodelled heave's (healthy planes read weak from 0.4-0.5 s on; "
        "docs/authority.md)",
    )
    model_memory_s: float = param(
        0.0,
        mavlink="MODEL_MEMOR",
        lo=0.0,
        hi=3600.0,
        unit="s",
        doc="the fin-free prediction uses the controller's A11, A12 low-passed with this time "
        "constant (0 = as they are): with a dead fin the identifier explains the missing "
        "response with them within seconds; 5 s finds a plane that jams mid-dive, at the "
        "cost of 0.3 s on a loose plane in a dive at 1.5 m/s (docs/authority.md)",
    )
    response_noise_radps: float = param(
        0.0074,
        mavlink="RESPO_NOISE",
        lo=1e-5,
        hi=1.0,
        unit="rad/s",
        doc="floor on the std of the one-tick pitch-rate prediction error (gyro noise on "
        "q(k) and q(k-1)); the window's own residual is used when larger",
    )
    confidence_sigmas: float = param(
        2.0,
        mavlink="CONFI_SIGMA",
        lo=0.0,
        hi=10.0,
        unit="1",
        doc="the effectiveness bound is estimate + n std",
    )
    max_std: float = param(
        0.12,
        mavlink="MAX_STD",
        lo=0.01,
        hi=10.0,
        unit="1",
        doc="no decision while the effectiveness estimate's std is above this (too little "
        "fin motion in the window; it grows as 1/u0^2); above lost_effectiveness/"
        "confidence_sigmas the bound clears only on a negative estimate, which a dead fin "
        "(0) rarely gives but a healthy plane's stale window can (docs/authority.md)",
    )
    lost_effectiveness: float = param(
        0.225,
        mavlink="LOST_EFFECT",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="fin effectiveness (of nominal) below which the stern plane counts as lost",
    )
    lost_s_min_radps: float = param(
        0.8,
        mavlink="LOST_S_MIN",
        lo=0.0,
        hi=10.0,
        unit="rad/s",
        doc="the response test decides only while abs(s) is at least this (the law is losing "
        "its surface, outside its boundary layer: a missing response matters only when the "
        "fin is needed)",
    )
    lost_hold_s: float = param(
        0.1,
        mavlink="LOST_HOLD",
        lo=0.0,
        hi=30.0,
        unit="s",
        doc="the bound must stay below lost_effectiveness",
    )
    saturation_lost_s: float = param(
        0.0,
        mavlink="SATURA_LOST",
        lo=0.0,
        hi=60.0,
        unit="s",
        doc="law at its stop with abs(s) growing this long, and the response estimate plus "
        "one std below lost_effectiveness: lost (0 = off: it raised false alarms)",
    )
    min_pitch_authority_rad: float = param(
        0.1745,
        mavlink="MIN_PIT_AUT",
        lo=0.0,
        hi=1.5,
        unit="rad",
        doc="the fin at its limit must hold at least this pitch against the restoring moment "
        "(nominal model: B1 u_lim / abs(A12), which grows as u0^2); below it the fin has no "
        "authority at this speed (REMUS, 20 deg fin: 10 deg below 0.69 m/s). 0 = off",
    )
    stop_response_s: float = param(
        1.0,
        mavlink="STOP_RESPON",
        lo=0.0,
        hi=60.0,
        unit="s",
        doc="the law at its stop (one side) this long, and until a nominal fin would have moved "
        "the pitch or rate by its tolerance over lost_effectiveness (a weak fin, low speed: "
        "longer), while neither the pitch nor the pitch rate has moved the way the fin pushes "
        "since the run began: lost (0 = off). A fin with no effect at a small error, and a jam "
        "the law fights (the vehicle accelerating against the command); the measured motion "
        "is judged, not the pitch-only model's prediction (at large pitch the heave makes it "
        "wrong by several times)",
    )
    stop_pitch_tolerance_rad: float = param(
        0.01,
        mavlink="STO_PIT_TOL",
        lo=0.0,
        hi=0.5,
        unit="rad",
        doc="a run at the stop whose pitch has moved less than this the fin's way counts as no "
        "pitch response (attitude noise is a few mrad)",
    )
    stop_rate_tolerance_radps: float = param(
        0.02,
        mavlink="STO_RAT_TOL",
        lo=0.0,
        hi=1.0,
        unit="rad/s",
        doc="a run at the stop whose pitch rate has moved less than this the fin's way counts "
        "as no pitch-rate response (gyro noise 0.005 rad/s per sample)",
    )
    stop_hold_fraction: float = param(
        0.25,
        mavlink="STO_HOL_FRA",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="a pitch that stays put at the stop but is displaced the fin's way by more than "
        "this share of what the fin at its limit holds (B1 u_lim / abs(A12)) is the fin holding "
        "it (a steep dive at the limit of a slow plane), not a fin with no response",
    )
    degraded_effectiveness: float = param(
        0.2,
        mavlink="DEGRA_EFFEC",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="identified fin effectiveness (B1_hat/B1_nom) below this, confirmed: degraded "
        "(healthy plants of the +-40 % family identify down to 0.2-0.23: the identified b "
        "is biased low by the unmodelled heave)",
    )
    degraded_hold_s: float = param(
        3.0,
        mavlink="DEGRAD_HOLD",
        lo=0.0,
        hi=600.0,
        unit="s",
        doc="an identified effectiveness below degraded_effectiveness this long is confirmed; "
        "degraded ends once it has been above degraded_exit_effectiveness this long",
    )
    degraded_exit_effectiveness: float = param(
        0.35,
        mavlink="DEG_EXI_EFF",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="degraded ends when the identified effectiveness has been above this for "
        "degraded_hold_s (hysteresis: a weak plane identified near degraded_effectiveness "
        "does not flicker between ok and degraded, nor its law between two scales)",
    )
    confident_variance_fraction: float = param(
        0.5,
        mavlink="CON_VAR_FRA",
        lo=0.0,
        hi=1.0,
        unit="1",
        doc="the identifier counts as confident once P_bb <= this share of its prior p0",
    )
    scale_min: float = param(
        0.2,
        mavlink="SCALE_MIN",
        lo=0.01,
        hi=1.0,
        unit="1",
        doc="floor on the law scale of a degraded fin",
    )
    rescale_law: bool = param(
        True,
        mavlink="RESCALE_LAW",
        doc="while degraded, a law flying the nominal model (smc; asmc on an identifier "
        "fallback) multiplies its B1 by law_scale (off: the verdict is only reported)",
    )

    def __post_init__(self) -> None:
        if self.degraded_exit_effectiveness < self.degraded_effectiveness:
            raise ValueError(
                f"authority.degraded_exit_effectiveness ({self.degraded_exit_effectiveness:g}) "
                f"must be at least authority.degraded_effectiveness "
                f"({self.degraded_effectiveness:g}): the hysteresis"
            )


@dataclass(frozen=True)
class AuthoritySample:
    """What the monitor reads each tick (raw samples; the model the law used this tick).

    ``fin_rad`` is the mean stern-plane angle over the period that ended with this sample
    as the controller rebuilds it from the reported (echoed) commands through the servo
    lag: what should have acted. ``row`` is ``(A11, A12, B1)`` of the controller's model,
    ``nominal_b1`` the nominal ``B1 = T beta_nom`` at the measured speed. ``b_variance``
    is the identifier's ``P_bb`` and ``b_prior_variance`` its ``p0`` (NaN without an
    identifier). ``saturated`` and ``s`` are the law's, from the previous tick.
    """

    pitch_rate_radps: float
    pitch_rad: float
    fin_rad: float
    row: tuple[float, float, float]
    nominal_b1: float
    b_variance: float = math.nan
    b_prior_variance: float = math.nan
    saturated: bool = False
    s: float = math.nan
    nominal_a12: float = math.nan  # the nominal model's A12 (with limit_rad: the pitch the
    limit_rad: float = math.nan  # fin at its limit holds; NaN: that check is off)
    nominal_a11: float = math.nan  # with nominal_a12: what a nominal fin at the stop moves


@dataclass(frozen=True)
class AuthorityStatus:
    """The monitor's verdict and the figures behind it."""

    health: str = "ok"  # ok | degraded | lost | no_authority (too slow for the fin)
    reason: str = ""
    law_scale: float = 1.0  # multiply a fixed model's B1 by this (1 unless degraded)
    response_effectiveness: float = math.nan  # kappa, relative to nominal
    response_std: float = math.nan
    identified_effectiveness: float = math.nan  # B1_hat / B1_nom
    identifier_confident: bool = False
    saturated_growing_s: float = 0.0
    stop_run_s: float = 0.0  # how long the law has been at its stop (one side)
    stop_pitch_toward_rad: float = math.nan  # pitch moved the fin's way over that run
    stop_rate_toward_radps: float = math.nan  # pitch rate moved the fin's way over that run
    lost_since_s: float = math.nan  # monitor time at which lost was declared
    time_s: float = 0.0  # monitor time (sum of dt_s since reset)


class AuthorityMonitor:
    """Stern-plane authority monitor (see the module docstring)."""

    def __init__(self, cfg: AuthorityConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget the window, the latch and the clock."""
        self._fin_response = FinResponse()
        self._below_s = 0.0
        self._sat_s = 0.0
        self._sat_s_abs = math.nan
        self._sat_run_s = 0.0
        self._stop = StopRun()
        self._weak_s = 0.0
        self._strong_s = 0.0
        self._slow = ""  # why the fin has no authority at this speed ("" = it has)
        self._held_rad = math.nan  # the pitch the fin at its limit holds (nominal model)
        self._degraded = False
        self._t_s = 0.0
        self._lost_reason = ""
        self._lost_at_s = math.nan
        self._status: AuthorityStatus | None = AuthorityStatus()
        self._raw: tuple[float, float, float, bool, bool] = (math.nan,) * 3 + (False, False)

    def gap(self) -> None:
        """A tick without evidence (the caller skipped it): the n-step history restarts, so
        no response sample spans the gap; the window, the verdict and the clock are kept."""
        self._fin_response.gap()

    def reconfigure(self, cfg: AuthorityConfig) -> None:
        """New thresholds live; the window and the latch are kept (disabling clears both)."""
        self.cfg = cfg
        if not cfg.enabled:
            self.reset()
        self._status = None  # the verdict is rebuilt with the new thresholds

    @property
    def ok(self) -> bool:
        """The verdict is ``ok`` (what :meth:`status` would say, without building it: the
        controller asks every tick)."""
        return not (self._raw[4] and (self._lost_reason or self._slow or self._degraded))

    def status(self) -> AuthorityStatus:
        """The verdict after the last step (built on demand: the tick only keeps numbers)."""
        st = self._status
        if st is not None:
            return st
        cfg = self.cfg
        kappa, std, ident_eff, confident, enabled = self._raw
        if not enabled:
            st = AuthorityStatus(time_s=self._t_s)
        else:
            if self._lost_reason:
                health, reason, scale = "lost", self._lost_reason, 1.0
            elif self._slow:
                health, reason, scale = "no_authority", self._slow, 1.0
            elif self._degraded:
                health = "degraded"
                scale = min(1.0, max(cfg.scale_min, ident_eff))
                reason = f"identified fin effectiveness {ident_eff:.2f} of nominal: law scaled"
            else:
                health, reason, scale = "ok", "", 1.0
            st = AuthorityStatus(
                health=health,
                reason=reason,
                law_scale=scale,
                response_effectiveness=kappa,
                response_std=std,
                identified_effectiveness=ident_eff,
                identifier_confident=confident,
                saturated_growing_s=self._sat_s,
                stop_run_s=self._stop.run_s,
                stop_pitch_toward_rad=self._stop.dth,
                stop_rate_toward_radps=self._stop.dq,
                lost_since_s=self._lost_at_s,
                time_s=self._t_s,
            )
        self._status = st
        return st

    def step(self, sample: AuthoritySample, dt_s: float) -> AuthorityStatus:
        """Update the evidence with one tick and return the verdict."""
        a11, a12, b1 = sample.row
        self.observe(
            sample.pitch_rate_radps,
            sample.pitch_rad,
            sample.fin_rad,
            a11,
            a12,
            b1,
            sample.nominal_b1,
            sample.b_variance,
            sample.b_prior_variance,
            sample.saturated,
            sample.s,
            dt_s,
            sample.nominal_a12,
            sample.limit_rad,
            sample.nominal_a11,
        )
        return self.status()

    def observe(
        self,
        q: float,
        th: float,
        u: float,
        a11: float,
        a12: float,
        b1: float,
        b1n: float,
        pv: float,
        p0: float,
        saturated: bool,
        s: float,
        dt_s: float,
        a12n: float = math.nan,
        limit_rad: float = math.nan,
        a11n: float = math.nan,
    ) -> None:
        """:meth:`step` with the sample's fields as plain floats (the controller's hot path).

        A sample with a non-finite field, a non-positive ``dt_s`` or no nominal fin is
        skipped (a gap: the verdict is kept, the n-step history restarts). ``a12n`` (the
        nominal model's ``A12``) and ``limit_rad`` (the fin limit) give the fin's pitch
        authority at this speed; without them that check is off. With ``a11n`` too (the
        nominal ``A11``) a run at the stop is judged only once a nominal fin would have
        shown (:meth:`~autopilot.control.fin_stop.StopRun.shown`); without it after
        ``stop_response_s``.
        """
        cfg = self.cfg
        if not cfg.enabled:
            if self._raw[4]:
                self._raw = (math.nan,) * 3 + (False, False)
                self._status = None
            return
        isf = math.isfinite
        if not (
            isf(q) and isf(th) and isf(u) and isf(a11) and isf(a12) and isf(b1) and isf(b1n)
        ) or not (isf(dt_s) and dt_s > 0.0 and b1n != 0.0):
            self.gap()
            return
        self._t_s += dt_s
        if self._too_slow(b1n, a12n, limit_rad):
            self.gap()  # nothing the fin does now says anything about the fin
            self._stop.reset()
            self._raw = (math.nan, math.nan, b1 / b1n, False, True)
            self._status = None
            return
        kappa, std = self._fin_response.update(q, th, u, a11, a12, b1n, dt_s, cfg)
        informative = std <= cfg.max_std  # False for NaN
        bound = kappa + cfg.confidence_sigmas * std if informative else math.nan
        s_abs = abs(s)
        if informative and s_abs >= cfg.lost_s_min_radps and bound < cfg.lost_effectiveness:
            self._below_s += dt_s
        else:
            self._below_s = 0.0

        # saturation with a growing sliding variable: how long the law has been at its
        # stop with |s| above its value when the run began
        if saturated and isf(s_abs):
            if isf(self._sat_s_abs):
                self._sat_run_s += dt_s
            else:
                self._sat_s_abs, self._sat_run_s = s_abs, 0.0
            self._sat_s = self._sat_run_s if s_abs > self._sat_s_abs else 0.0
        else:
            self._sat_s, self._sat_s_abs, self._sat_run_s = 0.0, math.nan, 0.0

        # the response at the stop: over a run of ticks with the law saturated on one side,
        # how far the measured pitch and pitch rate have moved the way the fin pushes them
        # (B1 u: a positive stern plane pitches nose-down). The regression above learns
        # nothing from a fin held still, and the pitch-only model's fin-free prediction is
        # several times off at large pitch (heave): only the measured motion is used.
        side = 0
        if saturated and u != 0.0:
            side = 1 if b1n * u > 0.0 else -1
        self._stop.update(side, q, th, dt_s, abs(b1n * u), a11n, a12n)

        # the identifier's b; in closed loop the trace bound keeps P_bb near p0, so a low
        # effectiveness that lasts degraded_hold_s is what confirms it in practice
        ident_eff = b1 / b1n
        if ident_eff < cfg.degraded_effectiveness:
            self._weak_s += dt_s
        else:
            self._weak_s = 0.0
        confident = (isf(pv) and p0 > 0.0 and pv <= cfg.confident_variance_fraction * p0) or (
            self._weak_s > 0.0 and self._weak_s >= cfg.degraded_hold_s
        )
        # degraded with hysteresis: entered on a confirmed low estimate, left only after
        # the estimate has been above the exit level for degraded_hold_s
        if not self._degraded:
            self._degraded = confident and ident_eff < cfg.degraded_effectiveness
            self._strong_s = 0.0
        else:
            self._strong_s = (
                self._strong_s + dt_s if ident_eff > cfg.degraded_exit_effectiveness else 0.0
            )
            if self._strong_s >= cfg.degraded_hold_s:
                self._degraded, self._strong_s = False, 0.0

        if not self._lost_reason:
            if self._below_s >= cfg.lost_hold_s and self._below_s > 0.0:
                self._lost_reason = (
                    f"no pitch response to the fin: effectiveness {kappa:.2f} +- {std:.2f} "
                    f"of nominal (< {cfg.lost_effectiveness:g}) for {self._below_s:.2f} s"
                )
            elif self._stop.shown(cfg) and (verdict := self._stop.verdict(th, self._held_rad, cfg)):
                self._lost_reason = self._stop.describe(verdict)
            elif (
                cfg.saturation_lost_s > 0.0
                and self._sat_s >= cfg.saturation_lost_s
                and isf(std)
                and abs(kappa) + std < cfg.lost_effectiveness
            ):
                self._lost_reason = (
                    f"fin at its stop {self._sat_s:.1f} s with |s| growing and "
                    f"effectiveness {kappa:.2f} of nominal"
                )
            if self._lost_reason:
                self._lost_at_s = self._t_s
        self._raw = (kappa, std, ident_eff, confident, True)
        self._status = None

    def _too_slow(self, b1n: float, a12n: float, limit_rad: float) -> bool:
        """Whether the fin at its limit holds less than ``min_pitch_authority_rad`` of pitch
        against the restoring moment (with 20 % hysteresis on the way back); sets the
        reason. Not latched: the verdict follows the speed."""
        floor = self.cfg.min_pitch_authority_rad
        if not (math.isfinite(a12n) and a12n != 0.0 and limit_rad > 0.0):
            self._slow, self._held_rad = "", math.nan
            return False
        if floor <= 0.0:
            self._slow, self._held_rad = "", abs(b1n / a12n) * limit_rad
            return False
        held = self._held_rad = abs(b1n / a12n) * limit_rad
        if held < (1.2 * floor if self._slow else floor):
            self._slow = (
                f"fin at its limit holds {math.degrees(held):.1f} deg of pitch at this speed "
                f"(< {math.degrees(floor):.0f} deg)"
            )
            return True
        self._slow = ""
        return False
