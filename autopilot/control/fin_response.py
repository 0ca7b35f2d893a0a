"""The authority monitor's response test: how much of the pitch-rate change the fin explains.

Over ``n = response_horizon_s/T`` ticks the fin-free part of the pitch-rate change
predicted by the model's row (its ``A11, A12`` low-passed over ``model_memory_s``) is
regressed on what the nominal fin should add, ``y = kappa x + c + d t``, over an
exponential window (``response_memory_s``); :meth:`FinResponse.update` gives ``kappa``
(the fin's effectiveness relative to the nominal model) and its standard error. The
verdict drawn from them is the :class:`~autopilot.control.authority.AuthorityMonitor`'s
(its module docstring has the reasoning). Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from autopilot.control.authority import AuthorityConfig


class FinResponse:
    """The n-step history, the model low-pass and the windowed regression of the response."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the history, the window and the low-passed model."""
        self._hist: list[tuple[float, float, float]] = []  # (q, theta, u) of the last ticks
        self._sw = self._sx = self._sy = self._sxx = self._sxy = self._syy = 0.0
        self._st = self._stt = self._sxt = self._syt = 0.0
        self._a11 = self._a12 = math.nan
        self._mk_key: tuple[float, float] | None = None
        self._mk = 1.0
        self._lam_key: tuple[float, float] | None = None
        self._lam = 1.0

    def gap(self) -> None:
        """A tick without evidence: the n-step history restarts (the window is kept)."""
        self._hist = []

    def update(
        self,
        q: float,
        th: float,
        u: float,
        a11: float,
        a12: float,
        b1n: float,
        dt_s: float,
        cfg: AuthorityConfig,
    ) -> tuple[float, float]:
        """Add one tick (finite samples, ``dt_s > 0``, ``b1n != 0``: the monitor checks);
        ``(kappa, std)`` of the window after it (NaN while it cannot tell)."""
        # the model's fin-free part, low-passed (model_memory_s): slow to learn a fault
        if math.isfinite(self._a11):
            key = (dt_s, cfg.model_memory_s)
            if key != self._mk_key:
                mm = cfg.model_memory_s
                self._mk_key, self._mk = key, (1.0 - math.exp(-dt_s / mm) if mm > 0.0 else 1.0)
            k = self._mk
            self._a11 += k * (a11 - self._a11)
            self._a12 += k * (a12 - self._a12)
        else:
            self._a11, self._a12 = a11, a12
        a11, a12 = self._a11, self._a12
        hist = self._hist
        n = max(1, round(cfg.response_horizon_s / dt_s))
        if len(hist) >= n:
            # n-step equation error: q(k) - q(k-n) against the model's sum over the n steps
            y = q - hist[-n][0]
            x = u
            for j in range(1, n + 1):
                qj, thj, uj = hist[-j]
                y -= (a11 - 1.0) * qj + a12 * thj
                if j < n:
                    x += uj
            self._add(b1n * x, y, dt_s, cfg.response_memory_s)
        hist.append((q, th, u))
        if len(hist) > n:
            del hist[: len(hist) - n]
        return self._estimate(cfg.response_noise_radps)

    def _add(self, x: float, y: float, dt_s: float, memory_s: float) -> None:
        """Forget, shift the window's time axis by ``dt_s`` (now = 0), add ``(x, y)``."""
        key = (dt_s, memory_s)
        if key != self._lam_key:
            self._lam_key, self._lam = key, math.exp(-dt_s / memory_s)
        lam = self._lam
        w, st = self._sw, self._st
        # old samples are dt_s older: t -> t - dt_s
        self._stt = lam * (self._stt - 2.0 * dt_s * st + dt_s * dt_s * w)
        self._st = lam * (st - dt_s * w)
        self._sxt = lam * (self._sxt - dt_s * self._sx)
        self._syt = lam * (self._syt - dt_s * self._sy)
        self._sw = lam * w + 1.0
        self._sx = lam * self._sx + x
        self._sy = lam * self._sy + y
        self._sxx = lam * self._sxx + x * x
        self._sxy = lam * self._sxy + x * y
        self._syy = lam * self._syy + y * y

    def _estimate(self, noise_radps: float) -> tuple[float, float]:
        """``(kappa, std)`` of the windowed regression ``y = kappa x + c + d t`` (NaN if unknown).

        The offset and the trend are partialled out (``[1, t]`` projected away with
        ``M = [[S_w, S_t], [S_t, S_tt]]``): only how ``y`` follows the fin *beyond* a ramp
        over the window counts as response.
        """
        sw, st, stt = self._sw, self._st, self._stt
        det = sw * stt - st * st
        if sw <= 4.0 or det <= 1e-12 * max(1.0, sw * stt):
            return math.nan, math.nan
        sx, sxt, sy, syt = self._sx, self._sxt, self._sy, self._syt
        # M^-1 [a, at]^T for a = x and a = y
        px1, pxt = (stt * sx - st * sxt) / det, (sw * sxt - st * sx) / det
        py1, pyt = (stt * sy - st * syt) / det, (sw * syt - st * sy) / det
        sxx = self._sxx - (sx * px1 + sxt * pxt)
        if sxx <= 0.0:
            return math.nan, math.nan
        sxy = self._sxy - (sx * py1 + sxt * pyt)
        syy = self._syy - (sy * py1 + syt * pyt)
        kappa = sxy / sxx
        resid = max(0.0, syy - kappa * sxy) / (sw - 3.0)
        sigma = max(noise_radps, math.sqrt(resid))
        return kappa, sigma / math.sqrt(sxx)
