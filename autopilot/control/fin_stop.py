"""The authority monitor's run at the stop: does a fin held at its limit move the vehicle?

The response regression (:mod:`autopilot.control.fin_response`) learns nothing from a fin
held still. While the law is saturated on one side, :class:`StopRun` follows the measured
pitch and pitch rate from the run's start, signed the way the fin pushes them (``B1 u``),
and beside them what a nominal fin would have moved by now: the nominal model from rest,
``q(k+1) = A11 q + A12 theta + B1 u``, ``theta(k+1) = theta + T q``, driven by the fin the
law commanded. The run is judged only once that nominal motion is unmistakable
(:meth:`StopRun.shown`), so the wait follows the vehicle's fin authority and speed instead
of a fixed time. The verdict drawn is the
:class:`~autopilot.control.authority.AuthorityMonitor`'s (docs/authority.md). Pure: no
I/O, no clock.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from autopilot.control.authority import AuthorityConfig


class StopRun:
    """One run of ticks with the law at its stop on one side."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """No run."""
        self.sign = 0  # the way the fin at its stop pushes q (+1, -1; 0: not at a stop)
        self.run_s = 0.0
        self.q0 = self.th0 = 0.0  # q, theta when the run began
        self.dq = self.dth = math.nan  # moved the fin's way since then (measured)
        self.eq = self.eth = math.nan  # what a nominal fin would have moved (NaN: no model)

    def update(
        self, side: int, q: float, th: float, dt_s: float, push: float, a11n: float, a12n: float
    ) -> None:
        """Follow the run: ``side`` the way the fin pushes q (0: not at a stop), ``push`` =
        ``|B1_nom u|`` this tick, ``a11n, a12n`` the nominal row (NaN: no nominal motion)."""
        if side == 0:
            self.reset()
        elif side != self.sign:
            self.sign, self.run_s = side, 0.0
            self.q0, self.th0 = q, th
            self.dq = self.dth = 0.0
            model = math.isfinite(a11n) and math.isfinite(a12n)
            self.eq = self.eth = 0.0 if model else math.nan
        else:
            self.run_s += dt_s
            self.dq = side * (q - self.q0)
            self.dth = side * (th - self.th0)
            eq, eth = self.eq, self.eth
            if math.isfinite(eq) and math.isfinite(a11n) and math.isfinite(a12n):
                self.eq = a11n * eq + a12n * eth + push
                self.eth = eth + dt_s * eq
            else:
                self.eq = self.eth = math.nan

    def shown(self, cfg: AuthorityConfig) -> bool:
        """Whether the run has lasted long enough for a fin to show: ``stop_response_s``, and
        a nominal fin would by now have moved the pitch or the pitch rate the fin's way by
        its tolerance over ``lost_effectiveness``. A fin that moved neither beyond its
        tolerance is then below ``lost_effectiveness`` of nominal, the response test's own
        bound. On REMUS's fin that takes well under ``stop_response_s``; on a fin with 12x
        less pitch acceleration per rad (the NPS AUV II) 1.5-3 s. Without the nominal row,
        ``stop_response_s`` alone."""
        if cfg.stop_response_s <= 0.0 or self.run_s + 1e-9 < cfg.stop_response_s:
            return False
        if not math.isfinite(self.eq):
            return True
        lost = cfg.lost_effectiveness
        if lost <= 0.0:
            return False  # no fin is below 0 of nominal
        return (
            self.eq * lost >= cfg.stop_rate_tolerance_radps
            or self.eth * lost >= cfg.stop_pitch_tolerance_rad
        )

    def verdict(self, th: float, held_rad: float, cfg: AuthorityConfig) -> str:
        """What the run says ("" = nothing wrong): the vehicle clearly turning against the
        fin, away from level; or neither pitch nor rate moving the fin's way while the pitch
        is not one the fin holds (``held_rad``: what the fin at its limit holds, NaN
        unknown)."""
        tol_th, tol_q = cfg.stop_pitch_tolerance_rad, cfg.stop_rate_tolerance_radps
        dth, dq = self.dth, self.dq
        if not (dth < tol_th and dq < tol_q) or self._restored(th, tol_th):
            return ""
        if dth < -tol_th and dq < -tol_q:
            return "the vehicle turns against it"
        if math.isfinite(held_rad) and self.sign * th > cfg.stop_hold_fraction * held_rad:
            return ""  # a steady pitch the fin's way: the fin is holding it
        return "no pitch response"

    def _restored(self, th: float, tol: float) -> bool:
        """The pitch moved against the fin, but back towards level: the restoring moment of
        a steep pitch beating a healthy fin that the model credits with too much (heave),
        not a moment of its own. A jam pitches the vehicle away from level."""
        return self.dth < -tol and abs(th) < abs(self.th0)

    def describe(self, verdict: str) -> str:
        """The ``lost`` reason: the run, the motion measured and a nominal fin's."""
        nominal = (
            f" (a nominal fin: {math.degrees(self.eth):+.1f} deg, {self.eq:+.2f} rad/s)"
            if math.isfinite(self.eq)
            else ""
        )
        return (
            f"fin at its stop {self.run_s:.1f} s, pitch {math.degrees(self.dth):+.1f} deg "
            f"and rate {self.dq:+.2f} rad/s its way{nominal}: {verdict}"
        )
