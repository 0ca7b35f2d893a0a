"""Sliding surface ``s = G^T e`` (paper eq. 16), designed against the current model.

Ackermann's formula for sliding surfaces in discrete time: with ``n-1`` chosen sliding
poles ``z_i``, ``G^T ~ e_n^T C^-1 P1(A0)``, normalised to ``g1 = 1`` (``s`` in rad/s); on
``s = 0`` the remaining motion has exactly the eigenvalues ``z_i``. For this model ``G``
depends on ``u0`` and ``T`` but not on the estimates, which enter the law through ``A0``
and ``B``. The poles are configured as continuous rates (1/s) and mapped to ``exp(p*T)``
each tick, so the same sliding dynamics hold at 10, 20 or 50 Hz. The paper's printed ``G =
[1, 0.15, 0.0001]`` is kept as :data:`PAPER_G`: one root of its sliding motion is
positive, so depth errors are never corrected. The derivation: docs/control.md section 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autopilot.control.types import clamp
from auv_common.settings import param

if TYPE_CHECKING:
    from autopilot.control.model import DiscreteModel


@dataclass(frozen=True)
class SurfaceConfig:
    """Sliding surface s = G^T e: designed from poles each tick, or the paper's fixed G."""

    design: str = param(
        "poles",
        mavlink="DESIGN",
        choices=("poles", "paper"),
        doc="'poles': Ackermann from sliding_poles_per_s against the current model; "
        "'paper': the printed G = [1, 0.15, 0.0001] (unstable sliding motion, kept for study)",
    )
    sliding_poles_per_s: tuple[float, ...] = param(
        (-1.5, -1.0, -0.5),
        mavlink="POLE{n}",
        lo=-20.0,
        hi=-0.01,
        unit="1/s",
        doc="continuous sliding poles (theta, depth, integral); discrete = exp(p*T); "
        "with integral off only the first two are used",
    )
    integral: bool = param(
        True,
        mavlink="INTEGRAL",
        doc="integral of depth error as a 4th surface state (removes steady offsets)",
    )
    integral_limit_ms: float = param(
        20.0, mavlink="INT_LIM", lo=0.0, hi=1e4, unit="m s", doc="clamp on the depth-error integral"
    )
    pitch_demand_limit: bool = param(
        True,
        mavlink="PIT_DEM_LIM",
        doc="bound the pitch the surface asks for (theta_r minus its depth-error and integral "
        "terms over g2) to the reference's pitch limit (sin(theta_max) - tracking margin): a "
        "depth error far off the reference is not traded for pitch beyond the limit",
    )
    authority_reference_rad: float = param(
        math.radians(20.0),
        mavlink="AUTHORI_REF",
        lo=0.0,
        hi=math.radians(45.0),
        unit="rad",
        doc="fin limit the sliding poles are tuned for: with a lower law.elevator_limit_rad "
        "the poles are scaled by (limit/reference)^(1/4), a slower surface that asks for "
        "less fin per metre of depth error (0 = off; a higher limit never speeds them up)",
    )
    integral_zone_m: float = param(
        2.0,
        mavlink="INT_ZONE",
        lo=0.0,
        hi=1e3,
        unit="m",
        doc="integrate only while |z - z_r| is below this (no wind-up on gross errors)",
    )
    integral_max_ref_pitch_rate_radps: float = param(
        0.03,
        mavlink="IN_MA_RE_PI",
        lo=0.0,
        hi=10.0,
        unit="rad/s",
        doc="integrate only while the reference pitch rate |q_r| is below this: in a steady "
        "dive or hold, not in a pitch-over or pull-out, whose depth lag is not a trim "
        "(10 = always)",
    )


#: The paper's fixed surface (section 5), ``x = [q, theta, z]``, no integral state.
PAPER_G: tuple[float, float, float] = (1.0, 0.15, 0.0001)


def discrete_poles(poles_per_s: tuple[float, ...], dt_s: float) -> tuple[float, ...]:
    """``exp(p*T)`` for each continuous pole."""
    return tuple(math.exp(p * dt_s) for p in poles_per_s)


def _poly_from_roots(roots: tuple[float, ...]) -> list[float]:
    """Monic polynomial coefficients, lowest power first."""
    coeffs = [1.0]
    for r in roots:
        nxt = [0.0] * (len(coeffs) + 1)
        for i, c in enumerate(coeffs):
            nxt[i + 1] += c
            nxt[i] -= r * c
        coeffs = nxt
    return coeffs


def design_surface(
    poles_z: tuple[float, ...], speed_mps: float, dt_s: float, a11: float = 1.0, a12: float = 0.0
) -> tuple[float, ...]:
    """``G`` (``g1 = 1``) placing the sliding poles ``poles_z`` (discrete) for ``A0``.

    ``len(poles_z)`` = 2 gives the 3-state surface ``[q, theta, z]``; 3 adds the depth-error
    integral as a 4th state. ``a11``, ``a12`` (``A0``'s first row) are accepted for
    generality; they drop out for this model structure (see the module docstring).
    """
    n = len(poles_z) + 1
    if n not in (3, 4):
        raise ValueError("need 2 (no integral) or 3 (with integral) sliding poles")
    ut = speed_mps * dt_s
    a = [[a11, a12, 0.0, 0.0], [dt_s, 1.0, 0.0, 0.0], [0.0, -ut, 1.0, 0.0], [0.0, 0.0, dt_s, 1.0]]
    coeffs = _poly_from_roots(poles_z)
    v = [0.0] * n
    v[n - 1] = 1.0
    g = [0.0] * n
    for j, c in enumerate(coeffs):
        for i in range(n):
            g[i] += c * v[i]
        if j < len(coeffs) - 1:
            v = [sum(v[k] * a[k][i] for k in range(n)) for i in range(n)]
    g0 = g[0]
    if g0 == 0.0 or not math.isfinite(g0):
        raise ValueError("surface design degenerate (u0*T must be non-zero)")
    return tuple(x / g0 for x in g)


def sliding_eigenvalues(
    g: tuple[float, ...], row: tuple[float, ...], speed_mps: float, dt_s: float
) -> np.ndarray:
    """Eigenvalues of ``A0 - B (G^T B)^-1 G^T (A0 - I)`` (equivalent-control closed loop).

    One of them is 1 (the ``s`` direction, held by ``s(k+1) = s(k)``); the others are
    the sliding poles. Analysis helper (numpy), not on the hot path.
    """
    n = len(g)
    a11, a12, b1 = row[0], row[1], row[2]
    a = np.zeros((n, n))
    a[0, 0], a[0, 1] = a11, a12
    a[1, 0], a[1, 1] = dt_s, 1.0
    a[2, 1], a[2, 2] = -speed_mps * dt_s, 1.0
    if n == 4:
        a[3, 2], a[3, 3] = dt_s, 1.0
    b = np.zeros(n)
    b[0] = b1
    gv = np.asarray(g, dtype=float)
    alpha = float(gv @ b)
    a_eq = a - np.outer(b, gv @ (a - np.eye(n))) / alpha
    return np.linalg.eigvals(a_eq)


def continuous_sliding_roots(g: tuple[float, ...], speed_mps: float) -> np.ndarray:
    """Continuous-time roots of the sliding motion of a 3-state ``G = [1, g2, g3]``.

    ``theta_dot = -g2*theta - g3*(z - z_r)``, ``z_dot = -u0*theta`` gives
    ``s^2 + g2*s - g3*u0 = 0``: stable only for ``g2 > 0`` and ``g3 < 0``.
    """
    _, g2, g3 = g
    return np.roots([1.0, g2, -g3 * speed_mps])


def design_surface_fast(
    poles_z: tuple[float, ...], speed_mps: float, dt_s: float
) -> tuple[float, ...]:
    """Closed form of :func:`design_surface` for this model (the tick's hot path).

    With ``v_j = e_n^T A0^j`` and ``P1 = sum(c_j lambda^j)`` (``c_{n-1} = 1``), for n = 4:
    ``v0 = [0,0,0,1]``, ``v1 = [0,0,T,1]``, ``v2 = [0,-uT^2,2T,1]``, ``v3 = [-uT^3,-3uT^2,3T,1]``;
    for n = 3: ``v0 = [0,0,1]``, ``v1 = [0,-uT,1]``, ``v2 = [-uT^2,-2uT,1]``.
    """
    t = dt_s
    u = speed_mps
    if len(poles_z) == 3:
        z1, z2, z3 = poles_z
        c2 = -(z1 + z2 + z3)
        c1 = z1 * z2 + z1 * z3 + z2 * z3
        c0 = -z1 * z2 * z3
        g0 = -u * t * t * t
        return (
            1.0,
            (-3.0 * u * t * t - c2 * u * t * t) / g0,
            (3.0 * t + 2.0 * t * c2 + t * c1) / g0,
            (1.0 + c2 + c1 + c0) / g0,
        )
    if len(poles_z) == 2:
        z1, z2 = poles_z
        c1 = -(z1 + z2)
        c0 = z1 * z2
        g0 = -u * t * t
        return (1.0, (-2.0 * u * t - c1 * u * t) / g0, (1.0 + c1 + c0) / g0)
    raise ValueError("need 2 (no integral) or 3 (with integral) sliding poles")


@dataclass(frozen=True)
class SurfaceStatus:
    """The surface in use and the depth-error integral after the last step."""

    g: tuple[float, ...]
    integral: float  # xi, m s


class SurfaceStage:
    """The sliding surface of one controller (its ``SurfaceConfig`` section): ``G`` for
    the speed and period, the bounded pitch demand, and the depth-error integral ``xi``
    with its anti-windup.

    ``fin_limit_rad`` slows a pole design for a lower fin limit than the poles were tuned
    for; ``sine_kinematics`` says whether the pitch limit bounds ``theta`` or
    ``sin(theta)``.
    """

    def __init__(self, cfg: SurfaceConfig, fin_limit_rad: float, sine_kinematics: bool) -> None:
        self.reconfigure(cfg, fin_limit_rad, sine_kinematics)
        self.reset()

    def reconfigure(self, cfg: SurfaceConfig, fin_limit_rad: float, sine_kinematics: bool) -> None:
        """New setting live: ``G`` is redesigned on the next step; the integral is kept
        while the new surface has one."""
        self.cfg = cfg
        self.fin_limit_rad = fin_limit_rad
        self.sine_kinematics = sine_kinematics
        self._key: tuple[float, float] | None = None
        if not self.uses_integral:
            self.xi = 0.0

    def reset(self) -> None:
        """Forget the integral and the designed surface."""
        self.xi = 0.0
        self._key = None
        self._g: tuple[float, ...] = PAPER_G

    @property
    def uses_integral(self) -> bool:
        """The surface has the depth-error integral state (a pole design with ``integral``)."""
        return self.cfg.integral and self.cfg.design == "poles"

    def status(self) -> SurfaceStatus:
        """The surface and the integral now."""
        return SurfaceStatus(g=self._g, integral=self.xi)

    def gains(self, speed_mps: float, dt_s: float) -> tuple[float, ...]:
        """``G`` for this speed and period (designed once per change of either)."""
        key = (speed_mps, dt_s)
        if key != self._key:
            sc = self.cfg
            if sc.design == "paper":
                self._g = PAPER_G
            else:
                n = 3 if sc.integral else 2
                # a lower fin limit than the poles were tuned for: a slower surface
                ref = sc.authority_reference_rad
                lim = self.fin_limit_rad
                c = (lim / ref) ** 0.25 if 0.0 < lim < ref else 1.0
                poles = tuple(math.exp(c * p * dt_s) for p in sc.sliding_poles_per_s[:n])
                self._g = design_surface_fast(poles, speed_mps, dt_s)
            self._key = key
        return self._g

    def pitch_demand(
        self,
        g: tuple[float, ...],
        thr: float,
        thr_next: float,
        ez: float,
        xi: float,
        pitch_lim: float,
    ) -> tuple[tuple[float, ...], float, float, float]:
        """The surface with its implied pitch bounded: ``(g, theta_ref, theta_ref_next, dir)``.

        ``s = g1 (q - q_r) + g2 (theta - theta_d)`` with
        ``theta_d = theta_r - (g3 (z - z_r) + g4 xi)/g2``: the pitch the surface asks for
        (0.6 rad per metre of depth error). ``theta_d`` is clamped to the reference's
        pitch limit ``sin(pitch_lim)`` (or ``|theta_r|`` while the reference is still
        outside it, after a start mid-manoeuvre); while clamped, the surface is
        ``g1 (q - q_r) + g2 (theta - theta_c)`` (``g3 = g4 = 0``, ``theta_c`` fixed),
        continuous with the linear one at the bound. ``dir`` is +1/-1 when clamped
        high/low (0 otherwise).
        """
        if not self.cfg.pitch_demand_limit or len(g) < 3 or g[1] <= 0.0:
            return g, thr, thr_next, 0.0
        lim = max(pitch_lim if self.sine_kinematics else math.sin(pitch_lim), abs(thr))
        depth_part = g[2] * ez + (g[3] * xi if len(g) > 3 else 0.0)
        th_d = thr - depth_part / g[1]
        if th_d > lim:
            return (g[0], g[1], 0.0, 0.0), lim, lim, 1.0
        if th_d < -lim:
            return (g[0], g[1], 0.0, 0.0), -lim, -lim, -1.0
        return g, thr, thr_next, 0.0

    def integrate(
        self,
        g: tuple[float, ...],
        model: DiscreteModel,
        ez: float,
        xi: float,
        u_raw: float,
        saturated: bool,
        clamp_dir: float,
        ref_pitch_rate_radps: float,
    ) -> None:
        """Depth-error integral, with conditional integration (anti-windup).

        Only within ``integral_zone_m`` of the reference and while the reference pitch
        rate is below ``integral_max_ref_pitch_rate_radps`` (a steady dive or the hold: the
        depth lag of a pitch-over or a pull-out is the heave the model leaves out, gone
        once the pitch is steady, and integrated it came back as an undershoot after the
        arrival); not while the fin is saturated in the direction the integral would push
        it (``d u / d xi = -(K/Delta) g4/alpha`` inside the layer), nor while the pitch
        demand is clamped and the integral would push it further.
        """
        sc = self.cfg
        if abs(ez) < sc.integral_zone_m and (
            abs(ref_pitch_rate_radps) <= sc.integral_max_ref_pitch_rate_radps
        ):
            new_xi = clamp(xi + model.dt_s * ez, sc.integral_limit_ms)
            push = -(new_xi - xi) * g[3] / (g[0] * model.b1)
            wound = clamp_dir != 0.0 and (new_xi - xi) * g[3] * clamp_dir < 0.0
            if not (saturated and push * u_raw > 0.0) and not wound:
                self.xi = new_xi
