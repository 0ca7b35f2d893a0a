"""What the online identifier's estimates mean, offline.

The identifier regresses the pitch-rate row ``q(k+1) = A11 q(k) + A12 theta(k) + B1
u_eff(k)`` on closed-loop data from a plant with heave, the Munk moment and a fin lag, so
its estimate cannot converge to the 3-state "truth": the best that regression can do on
the data is the *effective parameters*, the batch least-squares fit of the same
regression to the same samples (docs/control.md section 2). Here, as the paper's
``[a1, a2, b]``: :func:`effective_parameters` (that fit per segment of a run, the lagged
fin rebuilt as the controller does); :func:`convergence_time` (from when the estimate
stays within 5 % of a reference); :func:`windowed_fit` (the same fit over the
identifier's own memory window at every tick, with its 95 % band);
:func:`identified_band` (``autopilot identify``'s fit with its band); and
:func:`judge_estimates` (per segment, the share of ticks inside each band, first entry
and from when it stays inside, :func:`band_times`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from autopilot.control.identifier import IdentifierConfig
from autopilot.control.model import paper_from_row
from autopilot.identify.fit import mean_fin

PARAMS = ("a1", "a2", "b")
TOLERANCE = 0.05  # converged: within 5 % of the effective parameter


@dataclass(frozen=True)
class Segment:
    """The batch fit over ``[start_s, end_s)``: paper ``[a1, a2, b]`` and its quality."""

    start_s: float
    end_s: float
    paper: tuple[float, float, float]  # effective [a1, a2, b]
    row: tuple[float, float, float]  # effective [A11, A12, B1]
    residual_rms_radps: float  # one-step prediction error of the fit
    samples: int
    b_std: float  # standard error of b from the fit (same units as b)


def tick_period_s(t_s: np.ndarray) -> float:
    """The record's tick period (median spacing)."""
    return float(np.median(np.diff(t_s))) if len(t_s) > 1 else math.nan


def lagged_fin(u_applied: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """The mean fin angle over each period the identifier regresses on (``u_eff``)."""
    return mean_fin(np.asarray(u_applied, dtype=float), dt_s, tau_s)


def effective_parameters(
    record: Mapping[str, np.ndarray],
    boundaries_s: Sequence[float],
    fin_tau_s: float | None = None,
) -> list[Segment]:
    """Batch least squares of the identifier's regression per segment of ``record``.

    ``boundaries_s``: the times that split the run (e.g. the 25 s coefficient change);
    segments are ``[t0, b1), [b1, b2), ..., [bn, end]``. Pairs ``(k, k+1)`` with a
    non-finite sample (a dropout, a failsafe tick) are left out, as the identifier leaves
    them out. ``fin_tau_s`` defaults to the identifier's declared default.
    """
    tau = IdentifierConfig().fin_tau_s if fin_tau_s is None else fin_tau_s
    t = np.asarray(record["t_s"], dtype=float)
    q = np.asarray(record["pitch_rate_radps"], dtype=float)
    th = np.asarray(record["pitch_rad"], dtype=float)
    dt = tick_period_s(t)
    u = lagged_fin(np.asarray(record["elevator_applied_rad"], dtype=float), dt, tau)
    edges = [float(t[0]), *sorted(b for b in boundaries_s if t[0] < b < t[-1]), math.inf]
    x_all = np.column_stack([q[:-1], th[:-1], u[1:]])
    y_all = q[1:]
    ok = np.isfinite(x_all).all(axis=1) & np.isfinite(y_all)
    out = []
    for lo, hi in pairwise(edges):
        sel = ok & (t[:-1] >= lo) & (t[1:] < hi)
        x, y = x_all[sel], y_all[sel]
        if len(y) < 10:
            raise ValueError(f"segment {lo:g}-{hi:g} s has {len(y)} samples: too few to fit")
        row, *_ = np.linalg.lstsq(x, y, rcond=None)
        res = y - x @ row
        sigma2 = float(res @ res) / max(1, len(y) - 3)
        cov = sigma2 * np.linalg.inv(x.T @ x)
        a1, a2, b = paper_from_row(tuple(row), dt)
        out.append(
            Segment(
                start_s=lo,
                end_s=float(t[-1]) if math.isinf(hi) else hi,
                paper=(a1, a2, b),
                row=(float(row[0]), float(row[1]), float(row[2])),
                residual_rms_radps=math.sqrt(float(np.mean(res**2))),
                samples=len(y),
                b_std=dt * math.sqrt(float(cov[2, 2])),  # b = T*B1
            )
        )
    return out


def relative_error(est: np.ndarray, ref: np.ndarray | float) -> np.ndarray:
    """``(est - ref)/|ref|``; NaN where ``ref`` is 0 (a disconnected fin's true ``b``: no
    relative error is defined, and the plot leaves a gap instead of an infinity)."""
    est = np.asarray(est, dtype=float)
    ref = np.broadcast_to(np.asarray(ref, dtype=float), est.shape)
    out = np.full(est.shape, np.nan)
    np.divide(est - ref, np.abs(ref), out=out, where=ref != 0.0)
    return out


def convergence_time(
    t_s: np.ndarray,
    est: np.ndarray,
    ref: np.ndarray | float,
    start_s: float,
    end_s: float,
    tol: float = TOLERANCE,
) -> float:
    """Seconds after ``start_s`` from which ``|est - ref| <= tol |ref|`` holds to ``end_s``.

    ``inf`` when it is outside the tolerance at the segment's last sample (never converged).
    """
    t = np.asarray(t_s, dtype=float)
    sel = (t >= start_s) & (t < end_s)
    err = np.abs(relative_error(np.asarray(est)[sel], ref if np.isscalar(ref) else ref[sel]))
    ts = t[sel]
    bad = np.nonzero(~(err <= tol))[0]
    if not len(bad):
        return 0.0
    if bad[-1] == len(ts) - 1:
        return math.inf
    return float(ts[bad[-1] + 1] - start_s)


@dataclass(frozen=True)
class Convergence:
    """Per segment: the effective fit and each parameter's convergence time (s)."""

    segment: Segment
    to_effective_s: dict[str, float]
    to_truth_s: dict[str, float]
    final_error_effective: dict[str, float]  # relative, at the segment's last sample
    final_error_truth: dict[str, float]


def convergence(
    record: Mapping[str, np.ndarray],
    true_params: np.ndarray,
    boundaries_s: Sequence[float],
    fin_tau_s: float | None = None,
) -> list[Convergence]:
    """The identifier's ``[a1, a2, b]`` (record columns) against the segment's effective
    parameters and against the 3-state truth (``true_params``, shape (n, 3))."""
    t = np.asarray(record["t_s"], dtype=float)
    out = []
    for seg in effective_parameters(record, boundaries_s, fin_tau_s):
        sel = np.nonzero((t >= seg.start_s) & (t < seg.end_s + 1e-9))[0]
        last = sel[-1]
        to_eff, to_true, fe, ft = {}, {}, {}, {}
        for j, name in enumerate(PARAMS):
            est = np.asarray(record[name], dtype=float)
            to_eff[name] = convergence_time(t, est, seg.paper[j], seg.start_s, seg.end_s + 1e-9)
            to_true[name] = convergence_time(
                t, est, true_params[:, j], seg.start_s, seg.end_s + 1e-9
            )
            fe[name] = float(relative_error(est[last], seg.paper[j]))
            ft[name] = float(relative_error(est[last], true_params[last, j]))
        out.append(Convergence(seg, to_eff, to_true, fe, ft))
    return out


@dataclass(frozen=True)
class WindowedFit:
    """At every tick: the batch least-squares fit of the identifier's regression over its own
    memory window (weights ``rho^(k-j)``, ``rho = exp(-T/memory_s)``), as the paper's
    ``[a1, a2, b]``, with the half widths of their 95 % intervals (NaN until the window
    holds enough independent samples)."""

    t_s: np.ndarray
    paper: np.ndarray  # (n, 3)
    half95: np.ndarray  # (n, 3)


def windowed_fit(
    record: Mapping[str, np.ndarray], memory_s: float, fin_tau_s: float | None = None
) -> WindowedFit:
    """:class:`WindowedFit` of ``record`` (the identifier's regression, dead zone and
    clamps left out: what its memory window alone says).

    The covariance of the exponentially weighted fit is the sandwich
    ``s^2 R^-1 S R^-1`` (``R = sum w phi phi'``, ``S = sum w^2 phi phi'``, ``s^2`` the
    weighted residual variance over the effective sample count), carried to ``[a1, a2, b]``
    through the linear map of :func:`autopilot.control.model.paper_from_row`.
    """
    tau = IdentifierConfig().fin_tau_s if fin_tau_s is None else fin_tau_s
    t = np.asarray(record["t_s"], dtype=float)
    q = np.asarray(record["pitch_rate_radps"], dtype=float)
    th = np.asarray(record["pitch_rad"], dtype=float)
    dt = tick_period_s(t)
    u = lagged_fin(np.asarray(record["elevator_applied_rad"], dtype=float), dt, tau)
    rho = math.exp(-dt / memory_s)
    # [a1, a2, b] = c + J [A11, A12, B1]
    jac = np.array([[-1.0, 0.0, 0.0], [1.0, -dt, 0.0], [0.0, 0.0, dt]])
    n = len(t)
    paper = np.full((n, 3), np.nan)
    half = np.full((n, 3), np.nan)
    r_mat, s_mat = np.zeros((3, 3)), np.zeros((3, 3))
    r_vec = np.zeros(3)
    yy = w_sum = w2_sum = 0.0
    for k in range(n - 1):
        phi = np.array([q[k], th[k], u[k + 1]])
        y = q[k + 1]
        r_mat *= rho
        s_mat *= rho * rho
        r_vec *= rho
        yy *= rho
        w_sum *= rho
        w2_sum *= rho * rho
        if np.all(np.isfinite(phi)) and math.isfinite(y):
            r_mat += np.outer(phi, phi)
            s_mat += np.outer(phi, phi)
            r_vec += phi * y
            yy += y * y
            w_sum += 1.0
            w2_sum += 1.0
        n_eff = w_sum * w_sum / w2_sum if w2_sum > 0.0 else 0.0
        if n_eff < 10.0 or np.linalg.cond(r_mat) > 1e12:
            continue
        inv = np.linalg.inv(r_mat)
        row = inv @ r_vec
        rss = max(yy - 2.0 * row @ r_vec + row @ r_mat @ row, 0.0)  # weighted residuals
        s2 = rss / w_sum * n_eff / max(n_eff - 3.0, 1.0)
        cov = jac @ (s2 * inv @ s_mat @ inv) @ jac.T
        paper[k + 1] = paper_from_row(tuple(row), dt)
        half[k + 1] = 1.959963984540054 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    return WindowedFit(t, paper, half)


@dataclass(frozen=True)
class BandTimes:
    """How an estimate sits in a band over one segment (times after the segment's start)."""

    share_inside: float  # of the segment's ticks where the band is defined (NaN: none is)
    first_inside_s: float  # first tick inside; inf: never inside
    stays_inside_s: float  # inside on every tick from then to the end; inf: outside at the end


def band_times(
    t_s: np.ndarray,
    est: np.ndarray,
    centre: np.ndarray | float,
    half: np.ndarray | float,
    start_s: float,
    end_s: float,
) -> BandTimes:
    """:class:`BandTimes` of ``est`` in ``[centre - half, centre + half]`` over
    ``start_s <= t < end_s``.

    ``centre`` and ``half`` are per tick or constant. A tick where the band is not defined
    (NaN: a windowed fit still filling its window) or the estimate is not finite counts as
    outside for the first-entry and stays-inside times, and is left out of the share.
    """
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(est, dtype=float)
    c = np.broadcast_to(np.asarray(centre, dtype=float), t.shape)
    h = np.broadcast_to(np.asarray(half, dtype=float), t.shape)
    if e.shape != t.shape:
        raise ValueError(f"estimate has {e.shape} samples, t_s has {t.shape}")
    sel = (t >= start_s) & (t < end_s)
    if not sel.any():
        raise ValueError(f"no tick in the segment {start_s:g}-{end_s:g} s")
    ts = t[sel]
    defined = np.isfinite(c[sel]) & np.isfinite(h[sel])
    inside = np.zeros(len(ts), dtype=bool)
    inside[defined] = np.abs(e[sel][defined] - c[sel][defined]) <= h[sel][defined]
    share = float(inside[defined].mean()) if defined.any() else math.nan
    first = float(ts[np.argmax(inside)] - start_s) if inside.any() else math.inf
    bad = np.nonzero(~inside)[0]
    if not len(bad):
        stays = 0.0
    elif bad[-1] == len(ts) - 1:
        stays = math.inf
    else:
        stays = float(ts[bad[-1] + 1] - start_s)
    return BandTimes(share, first, stays)


@dataclass(frozen=True)
class IdentifiedBand:
    """The identification fit (``autopilot identify``'s report) as the paper's
    ``[a1, a2, b]`` at one speed and tick period, with 95 % half widths."""

    speed_mps: float
    paper: tuple[float, float, float]
    half95: tuple[float, float, float]
    structure: str


def identified_band(
    fit_report: Mapping[str, object], speed_mps: float, dt_s: float, structure: str = "paper"
) -> IdentifiedBand:
    """:class:`IdentifiedBand` of ``fit_report`` (the JSON ``autopilot identify`` writes).

    The fit's model is ``alpha_q = c_q u``, ``alpha_th = c_th``, ``beta = c_d u^2``
    (docs/identify.md), sampled as the identifier's row: ``a1 = -2 - T c_q u``,
    ``a2 = 1 + T c_q u - T^2 c_th``, ``b = T^2 c_d u^2``. The report gives each
    coefficient's 95 % half width but not their correlation, so ``a2``'s half width is the
    sum ``T u h(c_q) + T^2 h(c_th)``, never narrower than the true one.
    """
    try:
        params = fit_report["structures"][structure]["parameters"]  # type: ignore[index]
        value = {n: float(params[n]["value"]) for n in ("c_q", "c_th", "c_d")}
        ci = {n: float(params[n]["ci95"]) for n in ("c_q", "c_th", "c_d")}
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"not an identify fit report with a '{structure}' structure's c_q, c_th, c_d "
            f"(value, ci95): missing {exc}"
        ) from None
    u, dt = speed_mps, dt_s
    paper = (
        -2.0 - dt * value["c_q"] * u,
        1.0 + dt * value["c_q"] * u - dt * dt * value["c_th"],
        dt * dt * value["c_d"] * u * u,
    )
    half = (
        dt * u * ci["c_q"],
        dt * u * ci["c_q"] + dt * dt * ci["c_th"],
        dt * dt * u * u * ci["c_d"],
    )
    return IdentifiedBand(u, paper, half, structure)


@dataclass(frozen=True)
class EstimateJudgement:
    """One segment: each parameter's :class:`BandTimes` in the windowed fit's band and, when
    an identification fit was given, in its band."""

    start_s: float
    end_s: float
    windowed: dict[str, BandTimes]
    identified: dict[str, BandTimes] | None


def judge_estimates(
    record: Mapping[str, np.ndarray],
    fit: WindowedFit,
    boundaries_s: Sequence[float],
    identified: IdentifiedBand | None = None,
) -> list[EstimateJudgement]:
    """The online estimate (record columns ``a1, a2, b``) against ``fit``'s 95 % band and
    ``identified``'s, per segment (the start to the first boundary, ..., the last to the
    end, as :func:`effective_parameters` splits them)."""
    t = np.asarray(record["t_s"], dtype=float)
    edges = [float(t[0]), *sorted(b for b in boundaries_s if t[0] < b < t[-1]), math.inf]
    out = []
    for lo, hi in pairwise(edges):
        win, ident = {}, None if identified is None else {}
        for j, name in enumerate(PARAMS):
            est = np.asarray(record[name], dtype=float)
            win[name] = band_times(t, est, fit.paper[:, j], fit.half95[:, j], lo, hi)
            if ident is not None and identified is not None:
                ident[name] = band_times(t, est, identified.paper[j], identified.half95[j], lo, hi)
        out.append(EstimateJudgement(lo, float(t[-1]) if math.isinf(hi) else hi, win, ident))
    return out
