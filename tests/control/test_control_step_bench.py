"""The benchmark's numpy transcription computes the same step as the float hot path."""

from __future__ import annotations

from bench.control_step import FloatStep, NumpyStep, _inputs


def test_numpy_and_float_steps_agree() -> None:
    f, n = FloatStep(), NumpyStep()
    worst = max(abs(f(*a) - n(*a)) for a in _inputs(500))
    assert worst < 1e-9
