"""The discrete sliding-mode law (paper eqs. 15-24, design §4, corrected).

With ``e = x - r`` and ``s = G^T e`` (eq. 16), imposing ``s(k+1) = s(k)`` (eq. 17) on
``x(k+1) = A0 x + B u + d`` gives the equivalent control (eq. 18)::

    u_eq = alpha^-1 [ G^T (r(k+1) - r(k)) - G^T (A0 - I) x(k) - G^T d - g4*T*(z - z_r) ]
    u = u_eq - alpha^-1 * K * sat(s/Delta),   alpha = G^T B = g1*B1

with the switching term's sign corrected (the paper prints ``+ k sgn(s)``), so outside the
boundary layer ``|s|`` falls by ``K`` per tick and inside it contracts by ``1 - K/Delta``
(only for ``0 < K/Delta < 2``). The result is clamped to the stern-plane limit; anything
non-finite gives ``None`` (the caller outputs the safe position). Plain floats, one
function: this is the hot path. The derivation: docs/control.md section 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auv_common.settings import param


@dataclass(frozen=True)
class LawConfig:
    """Equivalent control (eq. 18) plus the sign-corrected saturated switching term (20, 24).

    In the boundary layer ``s(k+1) = (1 - K/Delta) s(k)``: ``0 < K/Delta < 2`` is
    required (checked here, so a bad file or PARAM_SET is refused at load).
    """

    switching_gain_radps: float = param(
        0.04,
        mavlink="SW_GAIN",
        lo=1e-6,
        hi=10.0,
        unit="rad/s",
        doc="K: per-tick reaching decrement of s",
    )
    boundary_layer_radps: float = param(
        0.28,
        mavlink="BND_LAYER",
        lo=1e-6,
        hi=10.0,
        unit="rad/s",
        doc="Delta: boundary-layer half width on s",
    )
    gain_reference_hz: float = param(
        20.0,
        mavlink="GAIN_REF",
        lo=0.0,
        hi=1000.0,
        unit="Hz",
        doc="tick rate at which K is specified; at other rates K is rescaled to keep the "
        "same in-layer contraction per second (0 = K is per tick at any rate)",
    )
    elevator_limit_rad: float = param(
        math.radians(20.0),
        mavlink="ELEV_LIM",
        lo=math.radians(5.0),
        hi=math.radians(45.0),
        unit="rad",
        doc="stern-plane clamp (at least 5 deg: with less the fin cannot hold the REMUS's trim "
        "and its depth against the current; with none, the reference follows a drifting "
        "vehicle 2 m past the target)",
    )
    safe_elevator_rad: float = param(
        0.0,
        mavlink="SAFE_ELEV",
        lo=-math.radians(45.0),
        hi=math.radians(45.0),
        unit="rad",
        doc="output on any non-finite input or result (trim; > 0 is nose-down for REMUS)",
    )

    def __post_init__(self) -> None:
        ratio = self.switching_gain_radps / self.boundary_layer_radps
        if not 0.0 < ratio < 2.0:
            raise ValueError(
                f"switching_gain/boundary_layer = {ratio:g} must be in (0, 2): "
                "inside the layer s(k+1) = (1 - K/Delta) s(k)"
            )
        if abs(self.safe_elevator_rad) > self.elevator_limit_rad:
            raise ValueError("safe_elevator_rad must lie within +-elevator_limit_rad")


def sat(x: float) -> float:
    """Unit saturation (eq. 24 with ``k = 1/Delta`` folded into the argument)."""
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def sliding_law(
    g: tuple[float, ...],
    row: tuple[float, float, float, float],
    speed_mps: float,
    dt_s: float,
    x: tuple[float, float, float, float],
    r: tuple[float, float, float],
    r_next: tuple[float, float, float],
    switching_gain: float,
    boundary_layer: float,
    depth_bias: float = 0.0,
    sine: bool = False,
) -> tuple[float, float, float, float] | None:
    """``(u_unclamped, s, u_eq, sat(s/Delta))`` for one tick, or None if non-finite.

    ``g``: surface, 3 or 4 entries (``g1`` first). ``row``: ``(A11, A12, B1, d)`` of the
    model (``d`` the pitch-rate bias per tick, 0 if not estimated). ``x``: measured
    ``(q, theta, z, xi)``. ``r``/``r_next``: ``(q_r, theta_r, z_r)`` at ``k`` and ``k+1``.
    ``depth_bias``: the depth row's disturbance per tick (``T*w_b``, m), 0 if unknown.
    ``sine``: the depth row predicts ``-u0 T sin(theta)`` instead of ``-u0 T theta``.
    """
    a11, a12, b1, d = row
    q, th, z, xi = x
    qr, thr, zr = r
    g1 = g[0]
    g2 = g[1]
    g3 = g[2]
    g4 = g[3] if len(g) > 3 else 0.0
    ez = z - zr
    s = g1 * (q - qr) + g2 * (th - thr) + g3 * ez + g4 * xi
    alpha = g1 * b1
    if alpha == 0.0:
        return None
    num = (
        g1 * ((a11 - 1.0) * q + a12 * th + d - (r_next[0] - qr))
        + g2 * (dt_s * q - (r_next[1] - thr))
        + g3 * (-speed_mps * dt_s * (math.sin(th) if sine else th) + depth_bias - (r_next[2] - zr))
        + g4 * dt_s * ez
    )
    u_eq = -num / alpha
    sw = sat(s / boundary_layer)
    u = u_eq - switching_gain * sw / alpha
    if not math.isfinite(u):
        return None
    return u, s, u_eq, sw


def period_switching_gain(law: LawConfig, dt_s: float) -> float:
    """``K`` for this period: the configured ``K`` holds at ``gain_reference_hz``.

    At another rate the in-layer contraction per second is kept:
    ``1 - K_T/Delta = (1 - K/Delta)^(T*f_ref)`` (for ``K/Delta < 1``), so 10, 20 and
    50 Hz see the same reaching dynamics and the same noise gain.
    """
    k, delta, f_ref = law.switching_gain_radps, law.boundary_layer_radps, law.gain_reference_hz
    ratio = k / delta
    if f_ref <= 0.0 or ratio >= 1.0:
        return k
    return delta * (1.0 - (1.0 - ratio) ** (dt_s * f_ref))
