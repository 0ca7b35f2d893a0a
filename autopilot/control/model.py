"""The discrete pitch/depth model of design §4 and its parameterisations.

Continuous (paper eq. 5, heave neglected), ``x = [q, theta, z]``: ``q_dot = alpha_q*q +
alpha_th*theta + beta*delta``, ``theta_dot = q``, ``z_dot = -u0*theta``; forward-Euler
sampled with period ``T`` (the form the paper's eq. 10 implies; its printed eq. 7 drops
``T`` and the identity terms). Three equivalent parameter sets: continuous ``(alpha_q,
alpha_th, beta)``; the first row of ``A`` and ``B``, ``(A11, A12, B1)``, what the
identifier estimates; and the paper's input-output ``(a1, a2, b)`` (eq. 10). Plain Python
floats: these are evaluated every tick and a 3x3 model is far cheaper without numpy call
overhead. The matrices and conversions: docs/control.md section 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from auv_common.settings import param


@dataclass(frozen=True)
class VehicleNominal:
    """REMUS 100 pitch-plane coefficients (Prestero 2001, design §5 table).

    They give the nominal continuous model of design §4, evaluated at the
    measured forward speed ``u0``:
    ``alpha_q = M_uq*u0/(Iyy - M_qdot)``, ``alpha_th = -W*zG/(Iyy - M_qdot)``,
    ``beta = M_uu_delta*u0^2/(Iyy - M_qdot)``. The fixed-parameter SMC uses these
    throughout; the adaptive SMC starts from them and falls back to them.
    """

    iyy_kgm2: float = param(
        3.45, mavlink="IYY", lo=0.01, hi=1e6, unit="kg m^2", doc="pitch inertia"
    )
    m_qdot_kgm2: float = param(
        -4.88,
        mavlink="M_QDOT",
        lo=-1e6,
        hi=0.0,
        unit="kg m^2/rad",
        doc="added pitch inertia M_qdot",
    )
    m_uq_kgm: float = param(
        -2.0, mavlink="M_UQ", lo=-1e6, hi=1e6, unit="kg m/rad", doc="pitch damping M_uq (times u0)"
    )
    m_uu_delta_kg: float = param(
        -6.15,
        mavlink="M_UU_DELTA",
        lo=-1e6,
        hi=-1e-6,
        unit="kg/rad",
        doc="fin moment M_uu_delta (times u0^2); < 0",
    )
    weight_n: float = param(299.0, mavlink="WEIGHT", lo=1.0, hi=1e6, unit="N", doc="weight W")
    zg_m: float = param(
        0.0196, mavlink="ZG", lo=0.0, hi=1.0, unit="m", doc="CG below CB (restoring arm)"
    )
    nominal_speed_mps: float = param(
        1.5,
        mavlink="NOM_SPEED",
        lo=0.1,
        hi=5.0,
        unit="m/s",
        doc="speed used when the measured speed is unusable",
    )
    min_speed_mps: float = param(
        0.3,
        mavlink="MIN_SPEED",
        lo=0.05,
        hi=5.0,
        unit="m/s",
        doc="floor on u0 in the model (depth needs speed)",
    )
    max_speed_mps: float = param(
        4.0, mavlink="MAX_SPEED", lo=0.1, hi=10.0, unit="m/s", doc="ceiling on u0 in the model"
    )


@dataclass(frozen=True)
class ContinuousParams:
    """Continuous 3-state pitch model coefficients (1/s, 1/s^2, rad/s^2 per rad)."""

    alpha_q: float
    alpha_th: float
    beta: float


def nominal_params(v: VehicleNominal, speed_mps: float) -> ContinuousParams:
    """Nominal ``(alpha_q, alpha_th, beta)`` of the REMUS coefficients at forward speed ``u0``."""
    inertia = v.iyy_kgm2 - v.m_qdot_kgm2
    return ContinuousParams(
        alpha_q=v.m_uq_kgm * speed_mps / inertia,
        alpha_th=-v.weight_n * v.zg_m / inertia,
        beta=v.m_uu_delta_kg * speed_mps * speed_mps / inertia,
    )


def model_speed(v: VehicleNominal, speed_mps: float | None) -> float:
    """The ``u0`` the model uses: the measurement if finite, clamped to the configured range.

    ``None`` (no speed source) or a non-finite value: ``nominal_speed_mps``.
    """
    if speed_mps is None or not math.isfinite(speed_mps):
        return v.nominal_speed_mps
    return min(max(speed_mps, v.min_speed_mps), v.max_speed_mps)


def row_from_continuous(p: ContinuousParams, dt_s: float) -> tuple[float, float, float]:
    """``(A11, A12, B1)`` = first row of ``A`` and ``B`` for period ``T``."""
    return (1.0 + dt_s * p.alpha_q, dt_s * p.alpha_th, dt_s * p.beta)


def continuous_from_row(row: tuple[float, ...], dt_s: float) -> ContinuousParams:
    """Inverse of :func:`row_from_continuous` (extra entries, e.g. a bias, are ignored)."""
    a11, a12, b1 = row[0], row[1], row[2]
    return ContinuousParams(alpha_q=(a11 - 1.0) / dt_s, alpha_th=a12 / dt_s, beta=b1 / dt_s)


def paper_from_row(row: tuple[float, ...], dt_s: float) -> tuple[float, float, float]:
    """The paper's ``[a1, a2, b]`` (eq. 10) from ``(A11, A12, B1)``.

    ``1 + T*alpha_q = A11 = -1 - a1``, ``T*alpha_th = A12 = -(1 + a1 + a2)/T``,
    ``T*beta = B1 = b/T``.
    """
    a11, a12, b1 = row[0], row[1], row[2]
    a1 = -1.0 - a11
    a2 = a11 - dt_s * a12
    b = dt_s * b1
    return (a1, a2, b)


def row_from_paper(abc: tuple[float, float, float], dt_s: float) -> tuple[float, float, float]:
    """``(A11, A12, B1)`` from the paper's ``[a1, a2, b]``."""
    a1, a2, b = abc
    return (-1.0 - a1, -(1.0 + a1 + a2) / dt_s, b / dt_s)


def paper_from_continuous(p: ContinuousParams, dt_s: float) -> tuple[float, float, float]:
    """The paper's ``[a1, a2, b]`` directly from continuous coefficients (for Fig. 5)."""
    return paper_from_row(row_from_continuous(p, dt_s), dt_s)


class DiscreteModel(NamedTuple):
    """The discrete model's first row ``(A11, A12, B1)`` together with its period ``T``.

    The three numbers mean nothing without the period they were sampled with (every
    conversion below needs it), so the controller carries them as one value rather than a
    bare tuple with ``dt`` passed beside it: a stale period cannot be paired with a new
    row by mistake. It is a tuple, so unpacking and indexing stay as cheap as before.
    """

    a11: float
    a12: float
    b1: float
    dt_s: float

    @classmethod
    def from_continuous(cls, p: ContinuousParams, dt_s: float) -> DiscreteModel:
        """Sample ``p`` with period ``dt_s`` (:func:`row_from_continuous`)."""
        a11, a12, b1 = row_from_continuous(p, dt_s)
        return cls(a11, a12, b1, dt_s)

    @property
    def row(self) -> tuple[float, float, float]:
        """``(A11, A12, B1)``."""
        return (self.a11, self.a12, self.b1)

    def continuous(self) -> ContinuousParams:
        """The continuous coefficients this row samples (:func:`continuous_from_row`)."""
        return continuous_from_row(self, self.dt_s)

    def paper(self) -> tuple[float, float, float]:
        """The paper's ``[a1, a2, b]`` (:func:`paper_from_row`) for this row's own period."""
        return paper_from_row(self, self.dt_s)

    def resampled(self, dt_s: float) -> DiscreteModel:
        """The same continuous model sampled with another period."""
        return DiscreteModel.from_continuous(self.continuous(), dt_s)


def state_matrices(
    row: tuple[float, ...], speed_mps: float, dt_s: float
) -> tuple[list[list[float]], list[float]]:
    """``A0`` (3x3) and ``B`` (3) of design §4 from the first row and ``u0``.

    Used by tests, the numpy reference and documentation; the hot path inlines it.
    """
    a11, a12, b1 = row[0], row[1], row[2]
    a = [[a11, a12, 0.0], [dt_s, 1.0, 0.0], [0.0, -speed_mps * dt_s, 1.0]]
    return a, [b1, 0.0, 0.0]
