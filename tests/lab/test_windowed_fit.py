"""The windowed batch fit is what the identifier's memory window alone says: an RLS with
the same forgetting and no dead zone or clamps lands on it, and its 95 % band holds the
parameters of the data it was fitted to."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.identifier import RlsIdentifier
from autopilot.control.model import paper_from_row
from auv_lab import estimation as E

DT = 0.05
ROW = (0.97, -0.035, -0.08)  # A11, A12, B1


def _record(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = th = 0.0
    cols: dict[str, list[float]] = {k: [] for k in ("t_s", "pitch_rate_radps", "pitch_rad",
                                                     "elevator_applied_rad")}  # fmt: skip
    u_prev = 0.0
    for k in range(n):
        cols["t_s"].append(k * DT)
        cols["pitch_rate_radps"].append(q + rng.normal(0.0, 0.002))
        cols["pitch_rad"].append(th)
        cols["elevator_applied_rad"].append(u_prev)
        u = float(rng.choice([-0.1, 0.1])) + 2.0 * th
        q, th = ROW[0] * q + ROW[1] * th + ROW[2] * u, th + DT * q
        u_prev = u
    return {k: np.asarray(v) for k, v in cols.items()}


def test_an_rls_without_dead_zone_or_clamps_lands_on_the_windowed_fit() -> None:
    rec = _record(600, 1)
    memory = 5.0
    wf = E.windowed_fit(rec, memory, fin_tau_s=0.0)
    rho = math.exp(-DT / memory)
    rls = RlsIdentifier((1.0, 0.0, -0.01), forgetting=rho, dead_zone=0.0, p0=1e6,
                        trace_max=1e12, b_min=0.0)  # fmt: skip
    q, th, u = rec["pitch_rate_radps"], rec["pitch_rad"], rec["elevator_applied_rad"]
    est = []
    for k in range(len(q) - 1):
        rls.update((q[k], th[k], u[k + 1]), q[k + 1])
        est.append(paper_from_row(tuple(rls.p), DT))
    est_arr = np.asarray(est)
    late = slice(200, None)  # the prior is forgotten
    np.testing.assert_allclose(est_arr[late], wf.paper[1:][late], rtol=1e-5, atol=1e-7)


def test_the_band_holds_the_true_parameters_about_95_percent_of_the_time() -> None:
    rec = _record(4000, 2)
    wf = E.windowed_fit(rec, 5.0, fin_tau_s=0.0)
    truth = np.asarray(paper_from_row(ROW, DT))
    ok = np.isfinite(wf.half95[:, 2])
    inside = np.abs(wf.paper[ok] - truth) <= wf.half95[ok]
    share = inside.mean(axis=0)
    assert np.all(share > 0.85) and np.all(share <= 1.0), share


def test_band_times_are_the_share_inside_the_first_entry_and_when_it_stays_inside() -> None:
    t = np.arange(10) * 1.0
    centre, half = np.zeros(10), np.ones(10)
    est = np.array([5, 5, 0, 5, 0, 0, 0, 0, 0, 0], dtype=float)
    bt = E.band_times(t, est, centre, half, 0.0, 10.0)
    assert (bt.share_inside, bt.first_inside_s, bt.stays_inside_s) == (0.7, 2.0, 4.0)
    # times are after the segment's start, and only its ticks count
    bt = E.band_times(t, est, centre, half, 3.0, 10.0)
    assert (bt.share_inside, bt.first_inside_s, bt.stays_inside_s) == (6 / 7, 1.0, 1.0)
    est[-1] = 5.0  # outside at the end: it never stays inside
    bt = E.band_times(t, est, 0.0, 1.0, 0.0, 10.0)  # a constant band, as the identification's
    assert (bt.share_inside, bt.first_inside_s, bt.stays_inside_s) == (0.6, 2.0, math.inf)
    assert E.band_times(t, np.full(10, 5.0), 0.0, 1.0, 0.0, 10.0).first_inside_s == math.inf


def test_a_tick_without_a_band_is_not_inside_and_not_counted_in_the_share() -> None:
    t = np.arange(6) * 0.5
    half = np.array([np.nan, np.nan, 1.0, 1.0, 1.0, 1.0])  # a window still filling
    est = np.array([0.0, 0.0, 0.0, 3.0, 0.0, np.nan])
    bt = E.band_times(t, est, np.zeros(6), half, 0.0, 3.0)
    assert bt.share_inside == 0.5  # 2 of the 4 ticks with a band (a NaN estimate is outside)
    assert bt.first_inside_s == 1.0 and bt.stays_inside_s == math.inf
    bt = E.band_times(t[:5], est[:5], np.zeros(5), half[:5], 0.0, 3.0)
    assert bt.stays_inside_s == 2.0
    with pytest.raises(ValueError, match="no tick in the segment 5-6 s"):
        E.band_times(t, est, 0.0, 1.0, 5.0, 6.0)
