"""Metrics of design §7 on synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_lab.metrics import compute_metrics

T = 0.05


def record(depth, target=10.0, pitch=None, elevator=None, pred=None, duration=50.0):
    t = np.arange(0.0, duration, T)
    z = depth(t)
    rec = {
        "t_s": t,
        "depth_m": z,
        "target_depth_m": np.full_like(t, target),
        "pitch_rad": np.zeros_like(t) if pitch is None else pitch(t),
        "elevator_cmd_rad": np.zeros_like(t) if elevator is None else elevator(t),
    }
    if pred is not None:
        rec["pred_error"] = pred(t)
    return rec


def test_ramp_then_hold_settling_overshoot_and_steady_error() -> None:
    # 0 -> 10 m ramp at 1 m/s, then 10 m exactly: enters +-0.5 m at t = 9.5 s, no overshoot
    rec = record(lambda t: np.minimum(t, 10.0))
    m = compute_metrics(rec, event_times_s=(25.0,))
    assert m.settling_time_s == pytest.approx(9.5, abs=T)
    assert m.overshoot_m == 0.0
    assert m.steady_rms_before_m == 0.0 and m.steady_rms_final_m == 0.0
    assert m.step_size_m == 10.0
    assert m.iae_m_s == pytest.approx(50.0, rel=1e-3)  # triangle 10 m x 10 s / 2


def test_overshoot_and_constant_offset() -> None:
    def depth(t):
        z = np.minimum(t, 10.3)  # overshoot 0.3 m and stays there until 20 s
        z = np.where(t > 20.0, 10.04, z)  # then a 4 cm offset
        return z

    m = compute_metrics(record(depth), event_times_s=(25.0,))
    assert m.overshoot_m == pytest.approx(0.3, abs=1e-9)
    assert m.steady_rms_before_m == pytest.approx(0.04, abs=1e-9)


def test_steady_error_rms_of_a_sine() -> None:
    m = compute_metrics(record(lambda t: 10.0 + 0.1 * np.sin(2 * np.pi * t)), event_times_s=(25.0,))
    assert m.steady_rms_before_m == pytest.approx(0.1 / math.sqrt(2), rel=1e-2)


def test_recovery_time_after_a_displacement() -> None:
    def depth(t):
        z = np.full_like(t, 10.0)
        after = t >= 25.0
        z[after] = 10.0 + 0.5 * np.exp(-(t[after] - 25.0) / 2.0)  # 0.1 m at 2 ln 5 s
        return z

    m = compute_metrics(record(depth), event_times_s=(25.0,))
    assert m.recovery_time_s == pytest.approx(2.0 * math.log(5.0), abs=T)
    never = compute_metrics(
        record(lambda t: np.where(t >= 25.0, 10.5, 10.0)), event_times_s=(25.0,)
    )
    assert math.isnan(never.recovery_time_s)


def test_chatter_peaks_and_prediction_error() -> None:
    rec = record(
        lambda t: np.full_like(t, 10.0),
        pitch=lambda t: 0.2 * np.sin(t),
        elevator=lambda t: np.where((np.arange(t.size) % 2) == 0, 0.1, -0.1),  # +-0.1 every tick
        pred=lambda t: np.where(t < 1.0, np.nan, 0.003),
    )
    m = compute_metrics(rec)
    duration = rec["t_s"][-1] - rec["t_s"][0]
    assert m.elevator_tv_radps == pytest.approx(0.2 * (rec["t_s"].size - 1) / duration)
    assert m.peak_elevator_rad == pytest.approx(0.1)
    assert m.peak_pitch_rad == pytest.approx(0.2, abs=1e-3)
    assert m.pred_error_rms == pytest.approx(0.003)


def test_never_settles_is_nan_and_as_dict_has_every_field() -> None:
    m = compute_metrics(record(lambda t: 0.5 * t / 5.0), event_times_s=(25.0,))  # too slow
    assert math.isnan(m.settling_time_s)
    d = m.as_dict()
    assert set(d) >= {
        "settling_time_s",
        "overshoot_m",
        "steady_rms_before_m",
        "iae_m_s",
        "recovery_time_s",
    }


def test_no_target_gives_nan_everywhere() -> None:
    rec = record(lambda t: t, target=math.nan)
    assert all(math.isnan(v) for v in compute_metrics(rec).as_dict().values())
