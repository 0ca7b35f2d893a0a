"""Online identifier: RLS with forgetting and dead zone (paper eqs. 25-29), guarded.

It regresses the *pitch-rate* row of the discrete model, ``y = q(k+1)``, ``phi = [q(k),
theta(k), u(k) (, 1)]``, ``p = [A11, A12, B1 (, d)]``, instead of the paper's pitch
regression: both carry the same three numbers (:mod:`autopilot.control.model` converts),
but at 20 Hz ``theta(k+1) ~ theta(k)`` makes the paper's regressor nearly collinear and its
``b`` tiny, so its information matrix is far worse conditioned. The estimate is always
reported as the paper's ``[a1, a2, b]``. The update (``K = P phi / (rho + phi^T P phi)``)
runs only outside the dead zone ``|eps| > g``. Guards (design §4): ``trace(P) <=
trace_max`` (so forgetting with no excitation cannot wind P up), ``sign(B1)`` kept and
``|B1| >= T*beta_min`` (the law divides by it), non-finite data or results rejected and
counted with the previous estimate kept; :meth:`reset` returns to the prior. The choice
and its figures: docs/control.md section 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auv_common.settings import param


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


def fin_lag_weights(dt_s: float, tau_s: float) -> tuple[float, float]:
    """``(decay, share)`` of the servo's first-order lag over one period ``dt_s``.

    ``decay = exp(-T/tau)``; ``share = (tau/T)(1 - decay)`` is the weight of the angle the
    fin started the period at in the period's mean angle (0, 0 for ``tau = 0``).
    """
    if tau_s <= 0.0:
        return 0.0, 0.0
    decay = math.exp(-dt_s / tau_s)
    return decay, tau_s / dt_s * (1.0 - decay)


def fin_mean_step(f: float, u_cmd: float, decay: float, share: float) -> tuple[float, float]:
    """One period of the lagged fin: ``(fin angle at the period's end, mean over it)``.

    ``f`` the angle at the period's start (NaN: unknown, taken as ``u_cmd``), ``u_cmd``
    the command held over the period. The regressor ``u`` of the identifier (and what the
    offline lab's batch fit rebuilds from a flight record's ``elevator_applied_rad``).
    """
    if f != f:
        f = u_cmd
    return decay * f + (1.0 - decay) * u_cmd, share * f + (1.0 - share) * u_cmd


@dataclass(frozen=True)
class IdentifierStatus:
    """Snapshot of the identifier after the last update."""

    estimate: tuple[float, ...]
    pred_error: float
    updated: bool
    trace_p: float
    rejected: int
    updates: int
    b_clamped: bool


class RlsIdentifier:
    """Dead-zone RLS with forgetting on a regression of ``n`` parameters (plain floats)."""

    def __init__(
        self,
        prior: tuple[float, ...],
        *,
        forgetting: float,
        dead_zone: float,
        p0: float,
        trace_max: float,
        b_index: int = 2,
        b_sign: float = -1.0,
        b_min: float = 0.0,
    ) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError("forgetting must be in (0, 1]")
        self.n = len(prior)
        self.prior = tuple(float(v) for v in prior)
        self.forgetting = forgetting
        self.dead_zone = dead_zone
        self.p0 = p0
        self.trace_max = trace_max
        self.b_index = b_index
        self.b_sign = 1.0 if b_sign >= 0.0 else -1.0
        self.b_min = b_min
        self.reset()

    def reset(self) -> None:
        """Back to the prior estimate and ``P = p0*I``; counters cleared."""
        n = self.n
        self.p = list(self.prior)
        self.cov = [[self.p0 if i == j else 0.0 for j in range(n)] for i in range(n)]
        self.pred_error = math.nan
        self.updated = False
        self.rejected = 0
        self.updates = 0
        self.b_clamped = False

    def set_tuning(
        self, *, forgetting: float, dead_zone: float, trace_max: float, b_min: float
    ) -> None:
        """Change tuning live, keeping the estimate and covariance (PARAM_SET)."""
        self.forgetting = forgetting
        self.dead_zone = dead_zone
        self.trace_max = trace_max
        self.b_min = b_min
        self._clamp_trace()
        self._clamp_b()

    def restart_covariance(self, p_restart: float) -> None:
        """``P = p_restart*I`` with the estimate kept (a covariance reset: the next samples
        move the estimate as if it were fresh, so a plant that changed is re-learnt in
        seconds instead of being crept toward through the old information)."""
        n = self.n
        self.cov = [[p_restart if i == j else 0.0 for j in range(n)] for i in range(n)]
        self._clamp_trace()

    def set_estimate(self, estimate: tuple[float, ...]) -> None:
        """Overwrite the estimate (e.g. a new prior on a speed change); P is kept."""
        self.p = [float(v) for v in estimate]
        self._clamp_b()

    def update(self, phi: tuple[float, ...] | list[float], y: float) -> bool:
        """One RLS step on regressor ``phi`` and output ``y``; True if the estimate moved."""
        self.updated = False
        n = self.n
        p = self.p
        eps = y
        for i in range(n):
            eps -= phi[i] * p[i]
        if not math.isfinite(eps):
            self.rejected += 1
            self.pred_error = math.nan
            return False
        self.pred_error = eps
        if abs(eps) <= self.dead_zone:
            return False
        if n == 3:
            return self._update3(phi, eps)
        cov = self.cov
        pphi = [sum(cov[i][j] * phi[j] for j in range(n)) for i in range(n)]
        den = self.forgetting
        for i in range(n):
            den += phi[i] * pphi[i]
        if not (math.isfinite(den) and den > 0.0):
            self.rejected += 1
            return False
        gain = [v / den for v in pphi]
        new_p = [p[i] + gain[i] * eps for i in range(n)]
        inv_rho = 1.0 / self.forgetting
        new_cov = [[(cov[i][j] - gain[i] * pphi[j]) * inv_rho for j in range(n)] for i in range(n)]
        if not all(math.isfinite(v) for v in new_p) or not all(
            math.isfinite(v) for r in new_cov for v in r
        ):
            self.rejected += 1
            return False
        # Symmetrise (round-off) and keep the diagonal positive.
        for i in range(n):
            for j in range(i + 1, n):
                m = 0.5 * (new_cov[i][j] + new_cov[j][i])
                new_cov[i][j] = m
                new_cov[j][i] = m
            if new_cov[i][i] <= 0.0:
                self.rejected += 1
                return False
        self.p = new_p
        self.cov = new_cov
        self._clamp_trace()
        self._clamp_b()
        self.updates += 1
        self.updated = True
        return True

    def _update3(self, phi: tuple[float, ...] | list[float], eps: float) -> bool:
        """:meth:`update` past the dead zone for ``n = 3``, unrolled (the tick's hot path).

        The same operations in the same order as the generic loop (``sum()`` starts from
        0), so the result is bit-for-bit the generic one, at about half the cost.
        """
        f0, f1, f2 = phi[0], phi[1], phi[2]
        (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = self.cov
        v0 = 0.0 + c00 * f0 + c01 * f1 + c02 * f2
        v1 = 0.0 + c10 * f0 + c11 * f1 + c12 * f2
        v2 = 0.0 + c20 * f0 + c21 * f1 + c22 * f2
        den = self.forgetting + f0 * v0 + f1 * v1 + f2 * v2
        if not (math.isfinite(den) and den > 0.0):
            self.rejected += 1
            return False
        k0, k1, k2 = v0 / den, v1 / den, v2 / den
        p = self.p
        new_p = [p[0] + k0 * eps, p[1] + k1 * eps, p[2] + k2 * eps]
        r = 1.0 / self.forgetting
        n00, n01, n02 = (c00 - k0 * v0) * r, (c01 - k0 * v1) * r, (c02 - k0 * v2) * r
        n10, n11, n12 = (c10 - k1 * v0) * r, (c11 - k1 * v1) * r, (c12 - k1 * v2) * r
        n20, n21, n22 = (c20 - k2 * v0) * r, (c21 - k2 * v1) * r, (c22 - k2 * v2) * r
        isf = math.isfinite
        if not (
            isf(new_p[0])
            and isf(new_p[1])
            and isf(new_p[2])
            and isf(n00)
            and isf(n01)
            and isf(n02)
            and isf(n10)
            and isf(n11)
            and isf(n12)
            and isf(n20)
            and isf(n21)
            and isf(n22)
        ):
            self.rejected += 1
            return False
        m01 = 0.5 * (n01 + n10)
        m02 = 0.5 * (n02 + n20)
        m12 = 0.5 * (n12 + n21)
        if n00 <= 0.0 or n11 <= 0.0 or n22 <= 0.0:
            self.rejected += 1
            return False
        self.p = new_p
        self.cov = [[n00, m01, m02], [m01, n11, m12], [m02, m12, n22]]
        self._clamp_trace()
        self._clamp_b()
        self.updates += 1
        self.updated = True
        return True

    def trace(self) -> float:
        """``trace(P)``."""
        return sum(self.cov[i][i] for i in range(self.n))

    def _clamp_trace(self) -> None:
        tr = self.trace()
        if tr > self.trace_max:
            scale = self.trace_max / tr
            self.cov = [[v * scale for v in r] for r in self.cov]

    def _clamp_b(self) -> None:
        k = self.b_index
        signed = self.p[k] * self.b_sign
        self.b_clamped = signed < self.b_min
        if self.b_clamped:
            self.p[k] = self.b_sign * self.b_min

    def status(self) -> IdentifierStatus:
        """Snapshot for logging."""
        return IdentifierStatus(
            estimate=tuple(self.p),
            pred_error=self.pred_error,
            updated=self.updated,
            trace_p=self.trace(),
            rejected=self.rejected,
            updates=self.updates,
            b_clamped=self.b_clamped,
        )
