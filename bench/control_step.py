"""Cost of one control step: identifier + surface + law, plain floats vs a numpy version.

The same math twice on the same inputs, timed per call with ``perf_counter_ns``:

* ``floats``: the project's hot path (``RlsIdentifier.update``, ``design_surface_fast``,
  ``sliding_law``), plain Python floats;
* ``numpy``: a straightforward numpy transcription (3x3 ``P`` as an array, ``G`` by
  Ackermann with ``matrix_power`` and ``inv`` of the controllability matrix, the law
  as vector products).

Also the whole ``SlidingModeController.step`` (adds the depth and pitch observers, the
governor and the guards). Target: median <= 25 us for the float step.
Run: ``python -m bench.control_step``.
"""

from __future__ import annotations

import math
import random
import time

import numpy as np

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.identifier import RlsIdentifier
from autopilot.control.law import sliding_law
from autopilot.control.model import nominal_params, row_from_continuous
from autopilot.control.surface import design_surface_fast
from autopilot.control.types import Measurement
from bench import Row

T = 0.05
U0 = 1.5
POLES = tuple(math.exp(p * T) for p in (-1.5, -1.0, -0.5))
K, DELTA = ControlConfig().law.switching_gain_radps, ControlConfig().law.boundary_layer_radps


def _inputs(n: int, seed: int = 1) -> list[tuple[float, float, float, float]]:
    rng = random.Random(seed)
    return [
        (rng.gauss(0, 0.05), rng.gauss(0, 0.1), 10.0 + rng.gauss(0, 0.1), rng.gauss(0, 0.1))
        for _ in range(n)
    ]


class FloatStep:
    """The hot path as the controller runs it."""

    def __init__(self) -> None:
        row = row_from_continuous(nominal_params(ControlConfig().vehicle, U0), T)
        self.ident = RlsIdentifier(
            row, forgetting=math.exp(-T / 10.0), dead_zone=0.0, p0=0.1, trace_max=1.0,
            b_sign=-1.0, b_min=T * 0.2,
        )  # fmt: skip
        self.prev = (0.0, 0.0)

    def __call__(self, q: float, th: float, z: float, u_applied: float) -> float:
        self.ident.update((self.prev[0], self.prev[1], u_applied), q)
        a11, a12, b1 = self.ident.p
        g = design_surface_fast(POLES, U0, T)
        res = sliding_law(
            g, (a11, a12, b1, 0.0), U0, T, (q, th, z, 0.1), (0.0, 0.0, 10.0),
            (0.0, 0.0, 10.0), K, DELTA,
        )  # fmt: skip
        self.prev = (q, th)
        return 0.0 if res is None else max(-0.35, min(0.35, res[0]))


class NumpyStep:
    """The same math written the obvious numpy way."""

    def __init__(self) -> None:
        row = row_from_continuous(nominal_params(ControlConfig().vehicle, U0), T)
        self.p = np.array(row)
        self.cov = np.eye(3) * 0.1
        self.rho = math.exp(-T / 10.0)
        self.prev = np.zeros(2)
        self.poly = np.poly(POLES)  # highest power first

    def surface(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        n = a.shape[0]
        ctrb = np.column_stack([np.linalg.matrix_power(a, k) @ b for k in range(n)])
        en = np.zeros(n)
        en[-1] = 1.0
        p1 = sum(
            c * np.linalg.matrix_power(a, len(self.poly) - 1 - i) for i, c in enumerate(self.poly)
        )
        g = en @ np.linalg.inv(ctrb) @ p1
        return g / g[0]

    def __call__(self, q: float, th: float, z: float, u_applied: float) -> float:
        phi = np.array([self.prev[0], self.prev[1], u_applied])
        eps = q - phi @ self.p
        pphi = self.cov @ phi
        gain = pphi / (self.rho + phi @ pphi)
        self.p = self.p + gain * eps
        self.cov = (self.cov - np.outer(gain, pphi)) / self.rho
        tr = np.trace(self.cov)
        if tr > 1.0:
            self.cov *= 1.0 / tr
        if self.p[2] > -T * 0.2:
            self.p[2] = -T * 0.2
        a11, a12, b1 = self.p
        a = np.array(
            [[a11, a12, 0, 0], [T, 1, 0, 0], [0, -U0 * T, 1, 0], [0, 0, T, 1]], dtype=float
        )
        b = np.array([b1, 0.0, 0.0, 0.0])
        g = self.surface(a, b)
        x = np.array([q, th, z, 0.1])
        r = np.array([0.0, 0.0, 10.0, 0.0])
        e = x - r
        s = g @ e
        alpha = g @ b
        dx = (a - np.eye(4)) @ x
        dx[3] = T * e[2]
        u = -(g @ dx) / alpha - K * np.clip(s / DELTA, -1.0, 1.0) / alpha
        self.prev = np.array([q, th])
        return float(np.clip(u, -0.35, 0.35))


def _time(fn, inputs) -> tuple[float, float]:
    pc = time.perf_counter_ns
    out = []
    for args in inputs:
        t0 = pc()
        fn(*args)
        out.append(pc() - t0)
    out.sort()
    return out[len(out) // 2] / 1000.0, out[int(0.99 * (len(out) - 1))] / 1000.0


def _controller_step_times(inputs) -> tuple[float, float]:
    ctl = make_controller(ControlConfig(), "asmc")
    meas = [Measurement(z, th, q, u, U0) for q, th, z, u in inputs]
    pc = time.perf_counter_ns
    out = []
    for m in meas:
        t0 = pc()
        ctl.step(m, 10.0, T)
        out.append(pc() - t0)
    out.sort()
    return out[len(out) // 2] / 1000.0, out[int(0.99 * (len(out) - 1))] / 1000.0


def run(quick: bool = False) -> list[Row]:
    """Median and p99 (us) of one step, floats and numpy side by side, and their ratio."""
    n = 3000 if quick else 30000
    inputs = _inputs(n)
    f_med, f_p99 = _time(FloatStep(), inputs)
    n_med, n_p99 = _time(NumpyStep(), inputs[: max(1000, n // 5)])
    c_med, c_p99 = _controller_step_times(inputs)
    f_chk, n_chk = FloatStep(), NumpyStep()
    worst = max(abs(f_chk(*a) - n_chk(*a)) for a in inputs[:500])
    return [
        Row("control step (floats) median", f_med, "us", "<= 25"),
        Row("control step (floats) p99", f_p99, "us"),
        Row("control step (numpy) median", n_med, "us"),
        Row("control step (numpy) p99", n_p99, "us"),
        Row("numpy / floats (median)", n_med / f_med, "x"),
        Row("numpy vs floats max |u| difference", worst, "rad", "< 1e-9"),
        Row("whole asmc step() median", c_med, "us", "<= 25"),
        Row("whole asmc step() p99", c_p99, "us"),
    ]


def main() -> None:
    """Print the rows."""
    for r in run():
        print(f"{r.name:36s} {r.value:10.3g} {r.unit:3s} {r.target}")


if __name__ == "__main__":
    main()
