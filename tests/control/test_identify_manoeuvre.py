"""The identification manoeuvre's state machine: settle, 3-2-1-1 on the hold, envelope cuts,
aborts on lost control, and the input sized from the model."""

from __future__ import annotations

import math

import pytest

from autopilot.identify.manoeuvre import Manoeuvre, ManoeuvreConfig, design

DT = 0.05


def _cfg(**kw: float) -> ManoeuvreConfig:
    base = dict(
        depth_m=5.0, amplitude_rad=math.radians(4.0), pulse_s=1.0,
        pitch_limit_rad=math.radians(30.0), depth_band_m=1.5, repetitions=2, gap_s=2.0,
        settle_s=1.0,
    )  # fmt: skip
    base.update(kw)
    return ManoeuvreConfig(**base)  # type: ignore[arg-type]


def _run(m: Manoeuvre, t0: float, t1: float, depth: float = 5.0, pitch: float = 0.0,
         mode: str = "control") -> list[tuple[float, float]]:  # fmt: skip
    out = []
    t = t0
    while t < t1 - 1e-9 and not m.finished:
        m.update(t, depth, pitch, mode)
        out.append((t, m.excitation_rad))
        t = round(t + DT, 6)
    return out


def test_it_excites_only_after_settling_at_the_depth() -> None:
    m = Manoeuvre(_cfg())
    _run(m, 0.0, 5.0, depth=3.0)  # still descending
    assert m.phase == "descend" and m.excitation_rad == 0.0
    _run(m, 5.0, 6.05)
    assert m.phase == "excite"


def test_the_input_is_a_3_2_1_1_with_alternating_sign_per_repetition() -> None:
    m = Manoeuvre(_cfg())
    trace = _run(m, 0.0, 40.0)
    start = next(t for t, e in trace if e != 0.0)
    a = math.radians(4.0)

    def at(t: float) -> float:
        return next(e for tt, e in trace if abs(tt - t) < 1e-6)

    assert at(start + 0.5) == pytest.approx(a)  # 3 pulses +
    assert at(start + 3.5) == pytest.approx(-a)  # 2 pulses -
    assert at(start + 5.5) == pytest.approx(a)  # 1 +
    assert at(start + 6.5) == pytest.approx(-a)  # 1 -
    assert at(start + 8.0) == 0.0  # the gap: plain hold
    assert at(start + 9.0 + 0.5) == pytest.approx(-a)  # second repetition, sign flipped
    assert m.phase == "done" and len(m.windows) == 2
    assert m.windows[0].end_s - m.windows[0].start_s == pytest.approx(9.0, abs=DT)


def test_leaving_the_pitch_envelope_cuts_the_input_and_halves_it() -> None:
    m = Manoeuvre(_cfg())
    _run(m, 0.0, 2.0)
    assert m.phase == "excite"
    m.update(2.0, 5.0, math.radians(31.0), "control")
    assert m.phase == "recover" and m.excitation_rad == 0.0 and m.interruptions == 1
    assert m.amplitude_rad == pytest.approx(math.radians(2.0))
    _run(m, 2.05, 3.2)
    assert m.phase == "excite"
    assert abs(m.excitation_rad) == pytest.approx(math.radians(2.0))


def test_a_vehicle_that_cannot_stay_in_the_depth_band_aborts() -> None:
    m = Manoeuvre(_cfg(min_amplitude_rad=math.radians(1.5)))
    t = 0.0
    for _ in range(5):
        _run(m, t, t + 1.5)
        t += 1.5
        m.update(t, 7.0, 0.0, "control")  # 2 m off: beyond the band
        t += DT
    assert m.phase == "aborted"
    assert "envelope" in m.reason and m.excitation_rad == 0.0


def test_a_failsafe_while_exciting_aborts_with_the_mode() -> None:
    m = Manoeuvre(_cfg())
    _run(m, 0.0, 2.0)
    m.update(2.0, 5.0, 0.0, "failsafe")
    assert m.phase == "aborted" and "failsafe" in m.reason and m.excitation_rad == 0.0
    m2 = Manoeuvre(_cfg())
    _run(m2, 0.0, 2.0)
    m2.update(2.0, 5.0, 0.0, "control", authority_lost=True)
    assert m2.phase == "aborted" and "authority" in m2.reason


def test_design_sizes_the_input_from_the_model() -> None:
    cfg = design(depth_m=5.0, alpha_th=-0.7, beta=-1.1, fin_limit_rad=math.radians(20.0),
                 pitch_limit_rad=math.radians(30.0), depth_band_m=1.5)  # fmt: skip
    # static pitch |beta/alpha_th| A = a sixth of the limit; pulse 1/sqrt(|alpha_th|)
    assert abs(-1.1 / -0.7) * cfg.amplitude_rad == pytest.approx(math.radians(5.0))
    assert cfg.pulse_s == pytest.approx(1.0 / math.sqrt(0.7))
    weak = design(depth_m=5.0, alpha_th=-0.7, beta=-0.01, fin_limit_rad=math.radians(20.0),
                  pitch_limit_rad=math.radians(30.0), depth_band_m=1.5)  # fmt: skip
    assert weak.amplitude_rad == pytest.approx(math.radians(20.0) / 3.0)  # capped


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="pulse_s"):
        _cfg(pulse_s=0.0)
    with pytest.raises(ValueError, match="settle_band_m"):
        _cfg(depth_band_m=0.2)
