"""The online estimate judged against the windowed batch fit's 95 % band and the
identification fit's (auv_lab.estimation.judge_estimates, auv_lab.estimate_report): the
windowed band means what it says on a SITL whose pitch model is the identifier's, the
identification fit is sampled as the identifier's row, and Fig. 5 with units shows both."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from autopilot.control.config import ControlConfig, IdentifierConfig
from autopilot.control.factory import make_controller
from autopilot.control.model import ContinuousParams, paper_from_continuous, paper_from_row
from auv_lab import estimate_report, estimation, experiment
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from auv_lab.figures import RunData
from sitl.plant import make_coefficients
from sitl.vehicle_config import load_vehicle

T = 0.05
VEHICLE = load_vehicle("config/vehicles/remus100.yaml")
#: REMUS with the pitch moment linear in (q, theta, fin) and no heave in it: the mass
#: matrix's off-diagonal added mass, the Munk moment and the quadratic damping are zero,
#: so the pitch row is exactly the identifier's 3-parameter model (up to sin(theta)).
KNOWN = dataclasses.replace(
    VEHICLE.plant, m_wdot_kg_m=0.0, z_qdot_kg_m_per_radian=0.0, m_uw_kg=0.0, m_ww_kg=0.0,
    m_qq_kg_m2_per_radian2=0.0,
)  # fmt: skip
MEMORY_S = IdentifierConfig().memory_s


def fit_report(c_q=(-0.24, 0.05), c_th=(-0.70, 0.2), c_d=(-0.738, 0.02)) -> dict:
    """An identify fit report's paper structure (value, 95 % half width per coefficient)."""
    params = {n: {"value": v, "ci95": h} for n, (v, h) in
              {"c_q": c_q, "c_th": c_th, "c_d": c_d, "d0": (0.0, 0.01)}.items()}  # fmt: skip
    return {"structures": {"paper": {"parameters": params, "speeds_mps": [1.5]}}}


def exact_paper(aq: float, ath: float, beta: float, dt: float) -> np.ndarray:
    """``[a1, a2, b]`` of the exact (zero-order-hold) sampling of ``q' = aq q + ath th +
    beta f``, ``th' = q``: the row the data of a linear plant obey."""
    a = np.array([[aq, ath], [1.0, 0.0]])
    phi, term, gam, gterm = np.eye(2), np.eye(2), dt * np.eye(2), dt * np.eye(2)
    for n in range(1, 30):
        term = term @ a * (dt / n)
        gterm = gterm @ a * (dt / (n + 1))
        phi, gam = phi + term, gam + gterm
    return np.array(paper_from_row((phi[0, 0], phi[0, 1], (gam @ [beta, 0.0])[0]), dt))


def _run(plant, seed: int = 1) -> RunData:
    res = run_closed_loop(make_controller(ControlConfig(), "asmc"), plant, VEHICLE.sensors,
                          paper_scenario(), seed)  # fmt: skip
    c = res.columns
    return RunData("asmc", c, c["true_depth_m"],
                   np.column_stack([c["true_a1"], c["true_a2"], c["true_b"]]),
                   res.event_times_s)  # fmt: skip


def _coverage(fit: estimation.WindowedFit, truth: np.ndarray, lo: float, hi: float):
    sel = (fit.t_s >= lo) & (fit.t_s < hi) & np.isfinite(fit.half95[:, 0])
    return (np.abs(fit.paper[sel] - truth) <= fit.half95[sel]).mean(axis=0)


def test_the_windowed_band_covers_the_true_parameters_where_the_model_is_the_identifiers() -> None:
    """Measured (paper scenario, sensor noise, seed 1): before the 25 s change the band holds
    the exactly sampled a1, a2 on 92 % of the ticks and b on all; after it, in the hold, b
    still on all, a1 on 37 %: with little excitation the gyro noise on the regressor q pulls
    A11 toward zero (errors in variables), a1 = -1 - A11 up by +0.026 against a band of
    +-0.017."""
    run = _run(KNOWN)
    fit = estimation.windowed_fit(run.record, MEMORY_S)
    for lo, hi, scale in ((0.0, 25.0, 1.0), (25.0, 60.0, 1.25)):
        k = make_coefficients(KNOWN, 1.5, scale=scale)
        truth = exact_paper(k.alpha_q, k.alpha_th, k.beta, T)
        cover = _coverage(fit, truth, lo, hi)
        if lo == 0.0:
            assert np.all(cover > 0.85), cover
        else:
            assert cover[2] > 0.85 and cover[0] < 0.6, cover
            sel = (fit.t_s >= lo) & np.isfinite(fit.half95[:, 0])
            assert np.median(fit.paper[sel, 0]) - truth[0] > np.median(fit.half95[sel, 0])


def test_with_the_heave_coupling_the_band_rarely_holds_the_3_state_truth() -> None:
    """On REMUS as shipped (heave in the pitch moment) the same band holds the 3-state b on
    under a fifth of the ticks (measured 11 %, seed 1): the data's b is not the truth's."""
    run = _run(VEHICLE.plant)
    fit = estimation.windowed_fit(run.record, MEMORY_S)
    ok = np.isfinite(fit.half95[:, 2])
    inside = np.abs(fit.paper[ok, 2] - run.true_params[ok, 2]) <= fit.half95[ok, 2]
    assert inside.mean() < 0.2, inside.mean()


def test_the_identification_fit_is_sampled_as_the_identifiers_row_with_a_safe_a2_band() -> None:
    rep = fit_report()
    band = estimation.identified_band(rep, 1.5, T)
    want = paper_from_continuous(ContinuousParams(-0.24 * 1.5, -0.70, -0.738 * 2.25), T)
    assert band.paper == pytest.approx(want, rel=1e-12)
    assert band.half95[0] == pytest.approx(T * 1.5 * 0.05)
    assert band.half95[2] == pytest.approx(T * T * 2.25 * 0.02)
    # every corner of the (c_q, c_th) intervals lies inside a2's band, the worst on its edge
    a2 = [paper_from_continuous(ContinuousParams(cq * 1.5, cth, 0.0), T)[1]
          for cq, cth in itertools.product((-0.29, -0.19), (-0.90, -0.50))]  # fmt: skip
    dev = max(abs(x - band.paper[1]) for x in a2)
    assert dev == pytest.approx(band.half95[1], rel=1e-9)


def test_a_report_without_the_paper_coefficients_is_refused_naming_what_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rep = fit_report()
    del rep["structures"]["paper"]["parameters"]["c_d"]
    with pytest.raises(ValueError, match="c_q, c_th, c_d .* missing 'c_d'"):
        estimation.identified_band(rep, 1.5, T)
    bad = tmp_path / "fit.json"
    bad.write_text('{"structures": {}}', encoding="utf-8")
    assert experiment.main(["paper", "--identified", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --identified {bad}: not an identify fit report") and (
        err.count("\n") == 1
    ), err
    bad.write_text("{not json", encoding="utf-8")
    assert experiment.main(["paper", "--identified", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith(f"error: --identified {bad}: not JSON: ")
    assert not (tmp_path / "o").exists()  # refused before anything flew


def test_judge_estimates_times_each_band_per_segment() -> None:
    t = np.arange(20) * 0.5  # 0 .. 9.5 s, the change at 5 s
    record = {"t_s": t, "a1": np.where(t < 2.0, 1.0, 0.0), "a2": np.zeros(20),
              "b": np.where(t < 7.0, 0.0, 1.0)}  # fmt: skip
    fit = estimation.WindowedFit(t, np.zeros((20, 3)), np.full((20, 3), 0.5))
    fit.half95[:2] = np.nan  # the window still filling
    ident = estimation.IdentifiedBand(1.5, (0.0, 2.0, 1.0), (0.1, 0.1, 0.1), "paper")
    before, after = estimation.judge_estimates(record, fit, [5.0], ident)
    assert (before.start_s, before.end_s, after.start_s, after.end_s) == (0.0, 5.0, 5.0, 9.5)
    w = before.windowed["a1"]
    assert (w.share_inside, w.first_inside_s, w.stays_inside_s) == (6 / 8, 2.0, 2.0)
    assert before.windowed["b"].stays_inside_s == 1.0  # inside once the window holds a fit
    assert after.windowed["b"].stays_inside_s == math.inf  # left it at 7 s
    assert after.identified is not None and before.identified is not None
    assert after.identified["b"].first_inside_s == 2.0
    assert after.identified["b"].stays_inside_s == 2.0
    assert before.identified["a2"].first_inside_s == math.inf


def test_fig5_with_units_draws_the_estimate_the_windowed_band_and_the_identification_band(
    tmp_path: Path,
) -> None:
    run = _run(VEHICLE.plant)
    rep = fit_report()
    fig = estimate_report.estimate_band_figure([run], MEMORY_S, "paper", rep)
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == list(estimate_report.AXIS_LABELS)
    assert all("(" in a.get_ylabel() for a in axes) and axes[-1].get_xlabel() == "time (s)"
    band = estimation.identified_band(rep, 1.5, T)
    for j, ax in enumerate(axes):
        labels = ax.get_legend_handles_labels()[1]
        assert {"asmc windowed fit, 95 %", "asmc online estimate",
                "identification fit at 1.5 m/s, 95 %"} <= set(labels)  # fmt: skip
        hatched = [c for c in ax.collections if c.get_hatch()]
        assert len(hatched) == 1
        y = hatched[0].get_paths()[0].vertices[:, 1]
        assert (y.min(), y.max()) == pytest.approx(
            (band.paper[j] - band.half95[j], band.paper[j] + band.half95[j])
        )
        est = next(ln for ln in ax.lines if ln.get_label() == "asmc online estimate")
        np.testing.assert_array_equal(est.get_ydata(), run.record[estimation.PARAMS[j]])
    plt.close(fig)
    text = estimate_report.band_text([run], MEMORY_S, rep)
    judged = estimate_report.judgements(run, MEMORY_S, rep)[2]
    bt = judged[1].windowed["b"]
    stays = "never" if math.isinf(bt.stays_inside_s) else f"{bt.stays_inside_s:.1f} s"
    sentence = text.split("asmc, 25-49.95 s, windowed fit: ")[1].split(". asmc, ")[0]
    assert f"; b {100 * bt.share_inside:.0f} % inside" in sentence
    assert sentence.rstrip(".").endswith(f"stays from {stays}"), sentence
    assert f"b {band.paper[2]:.5f} +- {band.half95[2]:.5f}" in text
