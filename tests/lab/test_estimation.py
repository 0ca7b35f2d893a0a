"""What the identifier's estimates mean (auv_lab.estimation): the batch
least-squares fit of the identifier's own regression per segment (the effective
parameters), the convergence time into 5 % of it, and the paper scenario's figures
(docs/control.md section 2)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.identifier import fin_lag_weights, fin_mean_step
from autopilot.control.model import paper_from_row
from auv_lab import estimation
from auv_lab.closed_loop import paper_scenario, run_closed_loop
from sitl.vehicle_config import load_vehicle

T = 0.05
VEHICLE = load_vehicle("config/vehicles/remus100.yaml")


def synthetic(rows: list[tuple[float, float, float]], n_each: int, seed: int = 3):
    """A record whose q follows ``rows[i]`` in segment i, through the 0.1 s fin lag, with
    0.003 rad/s of measurement noise on q, PRBS-like fin commands."""
    rng = random.Random(seed)
    decay, share = fin_lag_weights(T, 0.1)
    q = th = 0.0
    f = math.nan
    t, qs, ths, us = [], [], [], []
    u = 0.0
    for k in range(n_each * len(rows)):
        a11, a12, b1 = rows[k // n_each]
        if k % 10 == 0:
            u = rng.choice((-0.2, 0.2))
        f, mean = fin_mean_step(f, u, decay, share)
        t.append(k * T)
        qs.append(q + rng.gauss(0.0, 0.003))
        ths.append(th)
        us.append(u)
        q, th = a11 * q + a12 * th + b1 * mean, th + T * q
    # a record's tick k+1 reports the command held over (k, k+1) (the servo feedback)
    return {
        "t_s": np.array(t),
        "pitch_rate_radps": np.array(qs),
        "pitch_rad": np.array(ths),
        "elevator_applied_rad": np.array([us[0], *us[:-1]]),
    }


def test_the_batch_fit_recovers_each_segments_model() -> None:
    first = (1.0 - 0.36 * T, -0.70 * T, -1.66 * T)
    second = (1.0 - 0.45 * T, -0.70 * T, -2.08 * T)  # x1.25 at 30 s
    rec = synthetic([first, second], 600)
    segs = estimation.effective_parameters(rec, [30.0])
    assert [(s.start_s, round(s.end_s, 2)) for s in segs] == [(0.0, 30.0), (30.0, 59.95)]
    for seg, row in zip(segs, (first, second), strict=True):
        want = paper_from_row(row, T)
        assert seg.paper == pytest.approx(want, rel=0.02)
        assert abs(seg.paper[2] - want[2]) < 3 * seg.b_std  # its standard error means it


def test_convergence_time_is_when_the_error_stays_inside() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    est = np.where(t < 3.0, 2.0, 1.03)
    est[10] = 1.2  # one excursion at 5 s: converged only after it
    assert estimation.convergence_time(t, est, 1.0, 0.0, 10.0) == 5.5
    assert estimation.convergence_time(t, est, 1.0, 6.0, 10.0) == 0.0
    est[-1] = 1.5
    assert math.isinf(estimation.convergence_time(t, est, 1.0, 0.0, 10.0))


@pytest.fixture(scope="module")
def paper() -> list[estimation.Convergence]:
    res = run_closed_loop(
        make_controller(ControlConfig(), "asmc"),
        VEHICLE.plant,
        VEHICLE.sensors,
        paper_scenario(),
        1,
    )
    c = res.columns
    truth = np.column_stack([c["true_a1"], c["true_a2"], c["true_b"]])
    return estimation.convergence(c, truth, [25.0])


def test_paper_scenario_estimates_against_the_effective_parameters(paper) -> None:
    """Measured, in-process, 20 Hz, seed 1 (docs/control.md section 2): a1 and a2 stay
    within 5 % of the effective values from each segment's start (0 s after the start and
    after the 25 s change); b does not converge into 5 % of its effective value before the
    change (-46 % at 25 s; the fit itself pins b only to about +-10 %, one standard error)
    and does after it, 24.45 s after the change (+2.6 % at 50 s), 15x closer to the
    effective b than to the 3-state truth (+39 %): the estimate means the effective
    parameters, not the truth."""
    before, after = paper
    assert (before.segment.start_s, after.segment.start_s) == (0.0, 25.0)
    for cv in paper:
        assert cv.to_effective_s["a1"] == 0.0 and cv.to_effective_s["a2"] == 0.0
        assert 0.05 < cv.segment.b_std / abs(cv.segment.paper[2]) < 0.12
        assert abs(cv.final_error_truth["b"]) > 0.3  # heave coupling: truth out of reach
    assert math.isinf(before.to_effective_s["b"])  # not within 5 %: stated, not hidden
    assert after.to_effective_s["b"] <= 25.0  # 24.45 s: within 5 % at the segment's end
    assert abs(after.final_error_effective["b"]) < 0.05
    assert abs(after.final_error_effective["b"]) < abs(after.final_error_truth["b"]) / 3
    assert -0.6 < before.final_error_effective["b"] < -0.4
