"""Sliding surface ``s = G^T e`` (paper eq. 16), designed against the current model.

Design by Ackermann's formula for sliding surfaces (Ackermann & Utkin 1998), in
discrete time: with ``n`` states and ``n-1`` chosen sliding poles ``z_i``,

    G^T ~ e_n^T C^-1 P1(A0),   P1(lambda) = prod(lambda - z_i),   C = [B, A0 B, ...]

On ``s = 0`` held by the equivalent control (eq. 18) the remaining motion has exactly
the eigenvalues ``z_i``; the reaching mode adds ``1 - K/Delta``. For this model
(``B`` only in the ``q`` row, each state driven by the one before: q -> theta -> z ->
integral) ``e_n^T C^-1`` is a multiple of ``e_n^T``, so ``G^T ~ e_n^T P1(A0)`` and is
then normalised to ``g1 = 1`` (``s`` in rad/s). A consequence worth stating: rows
``e_n^T A0^j`` for ``j < n`` never reach ``A0``'s first row, so the designed ``G``
depends on ``u0`` and ``T`` but not on ``[a1, a2, b]``; the estimates enter the law
through ``A0``, ``B`` in the equivalent control.

The sliding poles are configured as continuous rates ``p`` (1/s) and mapped to
``z = exp(p*T)`` each tick, so the same sliding dynamics hold at 10, 20 or 50 Hz.

The paper's printed ``G = [1, 0.15, 0.0001]`` is kept as :data:`PAPER_G`. On
``s = 0`` it gives ``theta_dot = -0.15*theta - 1e-4*(z - z_r)`` with ``z_dot = -u0*theta``:
``s^2 + 0.15 s - 1e-4*u0``, one root positive (about ``+1e-3`` 1/s at 1.5 m/s), i.e.
unstable -- slowly, so a 50 s run hides it, but depth errors are never corrected.
"""

from __future__ import annotations

import math

import numpy as np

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
