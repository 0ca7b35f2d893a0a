"""Batch least-squares fit of the pitch-plane model from one identification dive (pure numpy).

Two structures of the discrete pitch-rate row the controller flies
(:mod:`autopilot.control.model`), with the nominal model's speed scaling (``alpha_q = c_q
u``, ``alpha_th = c_th``, ``beta = c_d u^2``) so that segments at several speeds fit one
set of coefficients: ``paper`` and ``heave`` (plus ``c_w u w``, the moment of the heave
the paper's model leaves out, ``w`` from the depth kinematics). ``f`` is the mean fin over
each period through the servo lag (:func:`autopilot.control.identifier.fin_mean_step`),
``d`` one constant per speed.

Every signal goes through the same zero-phase FIR filter first: at 20 Hz ``q(k+1) - q(k)``
is the size of the gyro noise, and noise on the regressor biases ``A11`` toward zero; the
filter commutes with the linear difference equation, so the relation holds for the filtered
signals. Their residuals are correlated over its length, so the covariance is the
Newey-West (HAC) estimate. The regressions in full: docs/identify.md "The fit".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from autopilot.control.identifier import fin_lag_weights, fin_mean_step

STRUCTURES = ("paper", "heave")
#: Two-sided 95 % quantile of the normal distribution (the fits have thousands of samples).
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Segment:
    """One contiguous stretch of ticks at one speed (numpy arrays of equal length)."""

    t_s: np.ndarray
    depth_m: np.ndarray
    pitch_rad: np.ndarray
    pitch_rate_radps: np.ndarray
    elevator_applied_rad: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("depth_m", "pitch_rad", "pitch_rate_radps", "elevator_applied_rad"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"segment column {name} has {len(getattr(self, name))} "
                                 f"samples, t_s has {n}")  # fmt: skip
        if len(self.speed_mps) != n:
            raise ValueError("segment column speed_mps has the wrong length")

    @property
    def speed(self) -> float:
        """The segment's speed (median of the speed the controller saw)."""
        return float(np.median(self.speed_mps))


@dataclass(frozen=True)
class PitchFit:
    """The fitted coefficients, their covariance and the fit's quality."""

    structure: str
    names: tuple[str, ...]
    estimate: np.ndarray
    covariance: np.ndarray
    residual_rms: float  # equation error, rad/s^2
    samples: int
    dt_s: float
    speeds_mps: tuple[float, ...]

    def value(self, name: str) -> float:
        return float(self.estimate[self.names.index(name)])

    def half_width95(self, name: str) -> float:
        """Half width of the 95 % interval of ``name``."""
        i = self.names.index(name)
        return float(Z95 * math.sqrt(max(self.covariance[i, i], 0.0)))

    def continuous(self, speed_mps: float) -> tuple[float, float, float]:
        """``(alpha_q, alpha_th, beta)`` at ``speed_mps``."""
        u = speed_mps
        return (self.value("c_q") * u, self.value("c_th"), self.value("c_d") * u * u)

    def heave_gain(self, speed_mps: float) -> float:
        """``alpha_w = c_w u`` (0 for the paper structure)."""
        return self.value("c_w") * speed_mps if "c_w" in self.names else 0.0

    def bias(self, speed_mps: float) -> float:
        """``d`` of the segment speed nearest ``speed_mps``."""
        i = int(np.argmin([abs(s - speed_mps) for s in self.speeds_mps]))
        return self.value(f"d{i}")


def savgol_weights(window: int, order: int, deriv: int, dt_s: float) -> np.ndarray:
    """Savitzky-Golay weights (centre value of the ``deriv``-th derivative of the local
    least-squares polynomial); ``window`` odd."""
    if window % 2 != 1 or window <= order:
        raise ValueError(f"window {window} must be odd and longer than the order {order}")
    half = window // 2
    x = np.arange(-half, half + 1, dtype=float)
    vander = np.vander(x, order + 1, increasing=True)
    coef = np.linalg.pinv(vander)[deriv] * math.factorial(deriv)
    return coef[::-1] / dt_s**deriv  # reversed: np.convolve flips the kernel


def smooth(x: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``x`` convolved with a centred kernel; the edges it cannot reach are NaN."""
    out = np.full(len(x), np.nan)
    half = len(weights) // 2
    if len(x) >= len(weights):
        out[half : len(x) - half] = np.convolve(x, weights, mode="valid")
    return out


def hann_weights(window: int) -> np.ndarray:
    """The zero-phase smoothing kernel every signal goes through (unit DC gain)."""
    w = np.hanning(window + 2)[1:-1]
    return w / w.sum()


def mean_fin(applied_rad: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """Mean stern-plane angle over each period from the applied commands (servo lag), as the
    online identifier rebuilds it; a non-finite command gives NaN and restarts the lag."""
    decay, share = fin_lag_weights(dt_s, tau_s)
    out = np.empty(len(applied_rad))
    f = math.nan
    for k, u in enumerate(applied_rad):
        u = float(u)
        if tau_s <= 0.0 or not math.isfinite(u):
            out[k], f = u, math.nan
            continue
        f, out[k] = fin_mean_step(f, u, decay, share)
    return out


def _period_fin(seg: Segment, dt_s: float, fin_tau_s: float) -> np.ndarray:
    """Mean fin over each period ``[t_k, t_k+1)``, at index ``k``.

    A tick's ``elevator_applied_rad`` is what the plant received over the period *before*
    it (the servo's report of the last command), so the period after tick ``k`` is sample
    ``k + 1``'s; the last tick's period is unknown (NaN).
    """
    f = mean_fin(seg.elevator_applied_rad, dt_s, fin_tau_s)
    return np.append(f[1:], np.nan)


def heave_estimate(seg: Segment, dt_s: float, window: int) -> np.ndarray:
    """``w = (z_dot + u sin theta)/cos theta`` from the smoothed depth rate (+ current)."""
    z_dot = smooth(seg.depth_m, savgol_weights(window, 2, 1, dt_s))
    theta = seg.pitch_rad
    return (z_dot + seg.speed_mps * np.sin(theta)) / np.cos(theta)


@dataclass(frozen=True)
class Regression:
    """Rows of the regression (one block per segment, filtered, NaN rows dropped)."""

    names: tuple[str, ...]
    blocks: list[tuple[np.ndarray, np.ndarray]]  # (X, y) per segment

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        return np.vstack([b[0] for b in self.blocks]), np.concatenate([b[1] for b in self.blocks])


def regression(
    segments: Sequence[Segment],
    structure: str,
    dt_s: float,
    fin_tau_s: float,
    *,
    smooth_window: int = 9,
    heave_window: int = 21,
    speed_groups: Sequence[float] | None = None,
) -> Regression:
    """The filtered regression of ``structure`` over ``segments`` (module docstring).

    ``speed_groups``: the speeds that get a bias of their own (default: each segment's
    speed, rounded to 0.05 m/s, once).
    """
    if structure not in STRUCTURES:
        raise ValueError(f"unknown model structure {structure!r}: one of {', '.join(STRUCTURES)}")
    groups = list(speed_groups) if speed_groups is not None else _groups(segments)
    names = ["c_q", "c_th", "c_d"] + (["c_w"] if structure == "heave" else [])
    names += [f"d{i}" for i in range(len(groups))]
    kern = hann_weights(smooth_window)
    blocks = []
    for seg in segments:
        u = seg.speed_mps
        f = _period_fin(seg, dt_s, fin_tau_s)
        cols = [u * seg.pitch_rate_radps, seg.pitch_rad, u * u * f]
        if structure == "heave":
            cols.append(u * heave_estimate(seg, dt_s, heave_window))
        filt = [smooth(c, kern) for c in cols]
        q_f = smooth(seg.pitch_rate_radps, kern)
        y = (q_f[1:] - q_f[:-1]) / dt_s
        x = [c[:-1] for c in filt]
        g = int(np.argmin([abs(s - seg.speed) for s in groups]))
        for i in range(len(groups)):
            x.append(np.full(len(y), 1.0 if i == g else 0.0))
        mat = np.column_stack(x)
        ok = np.isfinite(y) & np.all(np.isfinite(mat), axis=1)
        if ok.sum() > 0:
            blocks.append((mat[ok], y[ok]))
    if not blocks:
        raise ValueError("no usable samples: every segment is shorter than the filters")
    return Regression(tuple(names), blocks)


def _groups(segments: Sequence[Segment]) -> list[float]:
    out: list[float] = []
    for s in segments:
        v = round(s.speed / 0.05) * 0.05
        if all(abs(v - o) > 1e-9 for o in out):
            out.append(v)
    return out


def ols_hac(
    blocks: Sequence[tuple[np.ndarray, np.ndarray]], lags: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares over the stacked blocks; Newey-West covariance with ``lags`` lags
    (Bartlett weights), autocorrelation summed within each block only.

    Returns (estimate, covariance, residuals). Raises ValueError when the regressors are
    not independent (a constant fin: no excitation).
    """
    x = np.vstack([b[0] for b in blocks])
    y = np.concatenate([b[1] for b in blocks])
    n, p = x.shape
    if n <= p:
        raise ValueError(f"{n} samples for {p} parameters: too few to fit")
    xtx = x.T @ x
    cond = np.linalg.cond(xtx)
    if not np.isfinite(cond) or cond > 1e14:
        raise ValueError(f"the regressors are not independent (condition {cond:.3g}): "
                         "was the fin excited?")  # fmt: skip
    est = np.linalg.solve(xtx, x.T @ y)
    meat = np.zeros((p, p))
    resid_all = []
    for xb, yb in blocks:
        e = yb - xb @ est
        resid_all.append(e)
        s = xb * e[:, None]
        meat += s.T @ s
        for lag in range(1, min(lags, len(e) - 1) + 1):
            w = 1.0 - lag / (lags + 1.0)
            g = s[lag:].T @ s[:-lag]
            meat += w * (g + g.T)
    inv = np.linalg.inv(xtx)
    cov = inv @ meat @ inv * (n / (n - p))
    return est, cov, np.concatenate(resid_all)


def fit_pitch(
    segments: Sequence[Segment],
    structure: str,
    dt_s: float,
    fin_tau_s: float,
    *,
    smooth_window: int = 9,
    heave_window: int = 21,
) -> PitchFit:
    """Fit ``structure`` on ``segments`` (module docstring)."""
    groups = _groups(segments)
    reg = regression(
        segments, structure, dt_s, fin_tau_s,
        smooth_window=smooth_window, heave_window=heave_window, speed_groups=groups,
    )  # fmt: skip
    lags = smooth_window + (heave_window if structure == "heave" else 0)
    est, cov, resid = ols_hac(reg.blocks, lags)
    return PitchFit(
        structure=structure,
        names=reg.names,
        estimate=est,
        covariance=cov,
        residual_rms=float(np.sqrt(np.mean(resid * resid))),
        samples=len(resid),
        dt_s=dt_s,
        speeds_mps=tuple(groups),
    )


def prediction_error_rad(
    fit: PitchFit,
    segments: Sequence[Segment],
    fin_tau_s: float,
    *,
    horizon_s: float = 1.0,
    every: int = 5,
    smooth_window: int = 9,
    heave_window: int = 21,
) -> float:
    """RMS error of the pitch ``horizon_s`` ahead, predicted by ``fit`` from the (smoothed)
    measured pitch and pitch rate with the applied fin (and, for the heave structure, the
    kinematic heave estimate) over the horizon, from a start every ``every`` ticks.

    Held-out segments give the fit's prediction error on data it did not see (rad).
    """
    dt = fit.dt_s
    steps = max(1, round(horizon_s / dt))
    kern = hann_weights(smooth_window)
    errs: list[float] = []
    for seg in segments:
        u0 = seg.speed
        aq, ath, beta = fit.continuous(u0)
        aw, d = fit.heave_gain(u0), fit.bias(u0)
        f = _period_fin(seg, dt, fin_tau_s)
        q_m = smooth(seg.pitch_rate_radps, kern)
        th_m = smooth(seg.pitch_rad, kern)
        w = heave_estimate(seg, dt, heave_window) if aw else np.zeros(len(f))
        w = smooth(w, kern)
        for k0 in range(0, len(f) - steps, every):
            window = slice(k0, k0 + steps + 1)
            parts = (q_m[window], th_m[window], w[window], f[k0 : k0 + steps])
            if not all(np.all(np.isfinite(p)) for p in parts):
                continue
            q, th = q_m[k0], th_m[k0]
            for k in range(k0, k0 + steps):
                q, th = q + dt * (aq * q + ath * th + beta * f[k] + aw * w[k] + d), th + dt * q
            errs.append(th - th_m[k0 + steps])
    if not errs:
        raise ValueError("no held-out window long enough for the prediction horizon")
    e = np.asarray(errs)
    return float(np.sqrt(np.mean(e * e)))


def vehicle_coefficients(
    fit: PitchFit, inertia_kgm2: float, weight_n: float
) -> dict[str, tuple[float, float]]:
    """The nominal model's coefficients (``VehicleNominal`` keys) from the fit, each with
    its 95 % half width: ``M_uq = c_q I``, ``M_uu_delta = c_d I``, ``zG = -c_th I / W``.

    The fit sees only ratios to the pitch inertia ``I = Iyy - M_qdot``; the caller's
    ``inertia_kgm2`` (the configured one) fixes the scale.
    """
    i = inertia_kgm2
    return {
        "m_uq_kgm": (fit.value("c_q") * i, fit.half_width95("c_q") * i),
        "m_uu_delta_kg": (fit.value("c_d") * i, fit.half_width95("c_d") * i),
        "zg_m": (-fit.value("c_th") * i / weight_n, fit.half_width95("c_th") * i / weight_n),
    }
