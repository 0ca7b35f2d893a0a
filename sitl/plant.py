"""Nonlinear vertical-plane dynamics of REMUS 100 (Prestero 2001), integrated with RK4.

States: heave ``w`` (m/s, down +) and pitch rate ``q`` (rad/s, nose-up +) relative to the
water, depth ``z`` (m, down +), pitch ``theta`` (rad, nose-up +), along-track position
``x`` (m) and the stern-plane angle ``fin`` (rad) behind a first-order lag; surge ``u`` is
held by an assumed speed loop. The coupled heave and pitch equations (with the added-mass
matrix, the Munk moment and the restoring moment of ``z_G``) are docs/sitl-model.md
section 2. The hydrodynamic forces act on the water-relative velocity, so a uniform current
only adds to the kinematics; with ``speed_reference: ground`` the speed loop holds u0 over
ground. The fin lag is solved exactly over a step (the command is constant), so RK4 sees
the exact fin at its stages. The derivative is plain floats with precomputed constants:
numpy's per-call overhead would dominate for five states (bench/sitl_physics.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from sitl.vehicle_config import PlantConfig


@dataclass(frozen=True)
class Coefficients:
    """The plant's constants at one operating point (speed, scale, buoyancy, current)."""

    u_mps: float
    scale: float
    # inverse of the 2x2 mass matrix [[m - Z_wdot, -Z_qdot], [-M_wdot, Iyy - M_qdot]]
    i11: float
    i12: float
    i21: float
    i22: float
    # heave force terms
    z_w: float  # Z_uw u
    z_q: float  # (Z_uq + m) u
    z_ww: float
    z_fin: float  # Z_uu_delta u^2
    z_bg: float  # W - B (net weight, down +)
    z_qq: float  # m z_G
    # pitch moment terms
    m_w: float  # M_uw u
    m_q: float  # M_uq u
    m_ww: float
    m_qq: float
    m_fin: float  # M_uu_delta u^2
    m_theta: float  # -z_G W
    m_wq: float  # -m z_G
    # currents (earth frame)
    cx_mps: float
    cz_mps: float
    # continuous 3-state model of design §4
    alpha_q: float
    alpha_th: float
    beta: float


def make_coefficients(
    cfg: PlantConfig,
    speed_mps: float,
    scale: float = 1.0,
    net_buoyancy_n: float | None = None,
    current_horizontal_mps: float = 0.0,
    current_vertical_mps: float = 0.0,
    scale_added_mass: bool = True,
    fin_gain: float = 1.0,
) -> Coefficients:
    """Precompute every constant of the derivative for one operating point.

    ``scale`` multiplies all hydrodynamic coefficients (added mass too unless
    ``scale_added_mass`` is false); rigid-body and hydrostatic constants are not
    hydrodynamic and stay. ``net_buoyancy_n`` (B - W) overrides the config's B.
    ``fin_gain`` multiplies the stern plane's force and moment (a damaged plane; the
    ``fin_gain`` scenario event), so ``beta`` is the effective fin effectiveness.
    """
    f = scale
    fa = scale if scale_added_mass else 1.0
    u = speed_mps
    if cfg.speed_reference == "ground":
        u = speed_mps - current_horizontal_mps
    m = cfg.mass_kg
    a = m - fa * cfg.z_wdot_kg
    b = -fa * cfg.z_qdot_kg_m_per_radian
    c = -fa * cfg.m_wdot_kg_m
    iyy_eff = cfg.iyy_kg_m2 - fa * cfg.m_qdot_kg_m2_per_radian
    det = a * iyy_eff - b * c
    if det <= 0.0:
        raise ValueError(f"mass matrix with added mass x{fa:g} is not positive definite")
    net_b = cfg.net_buoyancy_n if net_buoyancy_n is None else net_buoyancy_n
    m_q = f * cfg.m_uq_kg_m_per_radian * u
    m_fin = fin_gain * f * cfg.m_uu_delta_kg_per_radian * u * u
    m_theta = -cfg.zg_m * cfg.weight_n
    return Coefficients(
        u_mps=u,
        scale=scale,
        i11=iyy_eff / det,
        i12=-b / det,
        i21=-c / det,
        i22=a / det,
        z_w=f * cfg.z_uw_kg_per_m * u,
        z_q=(f * cfg.z_uq_kg_per_radian + m) * u,
        z_ww=f * cfg.z_ww_kg_per_m,
        z_fin=fin_gain * f * cfg.z_uu_delta_kg_per_m_radian * u * u,
        z_bg=-net_b,
        z_qq=m * cfg.zg_m,
        m_w=f * cfg.m_uw_kg * u,
        m_q=m_q,
        m_ww=f * cfg.m_ww_kg,
        m_qq=f * cfg.m_qq_kg_m2_per_radian2,
        m_fin=m_fin,
        m_theta=m_theta,
        m_wq=-m * cfg.zg_m,
        cx_mps=current_horizontal_mps,
        cz_mps=current_vertical_mps,
        alpha_q=m_q / iyy_eff,
        alpha_th=m_theta / iyy_eff,
        beta=m_fin / iyy_eff,
    )


State = TypeVar("State", float, np.ndarray)


def derivatives(
    k: Coefficients, w: State, q: State, z: State, theta: State, fin: State | float
) -> tuple[State, State, State, State, State]:
    """(w_dot, q_dot, z_dot, theta_dot, x_dot) at a state: the reference form of the model.

    :meth:`Plant.step` inlines exactly this; tests check the two agree. The state may be
    floats or numpy arrays of states (an offline planner rolls many out at once,
    :mod:`auv_lab.oracle`); an offline check that inverts the model for the fin uses it
    too (:func:`auv_lab.spec.pitch_limited_settling_s`).
    """
    s = np.sin(theta)
    c = np.cos(theta)
    u = k.u_mps
    heave = k.z_w * w + k.z_q * q + k.z_ww * w * abs(w) + k.z_qq * q * q + k.z_fin * fin
    heave += k.z_bg * c
    pitch = k.m_w * w + k.m_q * q + k.m_ww * w * abs(w) + k.m_qq * q * abs(q) + k.m_wq * w * q
    pitch += k.m_fin * fin + k.m_theta * s
    w_dot = k.i11 * heave + k.i12 * pitch
    q_dot = k.i21 * heave + k.i22 * pitch
    z_dot = w * c - u * s + k.cz_mps
    x_dot = u * c + w * s + k.cx_mps
    return w_dot, q_dot, z_dot, q, x_dot


class Plant:
    """The integrated vehicle state and its operating point; advanced by fixed RK4 steps."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.w_mps = cfg.initial_heave_mps
        self.q_radps = cfg.initial_pitch_rate_radps
        self.z_m = cfg.initial_depth_m
        self.theta_rad = cfg.initial_pitch_rad
        self.x_m = 0.0
        self.fin_rad = 0.0
        self.fin_cmd_rad = 0.0
        self.speed_mps = cfg.speed_mps
        self.scale = 1.0
        self.scale_added_mass = True
        self.net_buoyancy_n = cfg.net_buoyancy_n
        self.current_horizontal_mps = 0.0
        self.current_vertical_mps = 0.0
        self.fin_gain = 1.0
        self.k = self._coefficients()

    # -- operating point -------------------------------------------------------------------
    def _coefficients(self) -> Coefficients:
        return make_coefficients(
            self.cfg,
            self.speed_mps,
            self.scale,
            self.net_buoyancy_n,
            self.current_horizontal_mps,
            self.current_vertical_mps,
            self.scale_added_mass,
            self.fin_gain,
        )

    def set_operating_point(
        self,
        *,
        speed_mps: float | None = None,
        scale: float | None = None,
        scale_added_mass: bool | None = None,
        net_buoyancy_n: float | None = None,
        current_horizontal_mps: float | None = None,
        current_vertical_mps: float | None = None,
        fin_gain: float | None = None,
    ) -> None:
        """Change any of the held quantities (a scenario event) and recompute the constants."""
        if speed_mps is not None:
            self.speed_mps = speed_mps
        if scale is not None:
            self.scale = scale
        if scale_added_mass is not None:
            self.scale_added_mass = scale_added_mass
        if net_buoyancy_n is not None:
            self.net_buoyancy_n = net_buoyancy_n
        if current_horizontal_mps is not None:
            self.current_horizontal_mps = current_horizontal_mps
        if current_vertical_mps is not None:
            self.current_vertical_mps = current_vertical_mps
        if fin_gain is not None:
            self.fin_gain = fin_gain
        self.k = self._coefficients()

    def command_fin(self, fin_cmd_rad: float) -> float:
        """Set the stern-plane setpoint, clamped to the limit; returns the clamped value."""
        lim = self.cfg.fin_limit_rad
        self.fin_cmd_rad = max(-lim, min(lim, fin_cmd_rad))
        return self.fin_cmd_rad

    # -- integration ----------------------------------------------------------------------
    def fin_decay(self, h_s: float) -> tuple[float, float]:
        """(exp(-h/(2 tau)), exp(-h/tau)): the exact lag factors at RK4's mid and end stage."""
        tau = self.cfg.fin_tau_s
        if tau <= 0.0:
            return 0.0, 0.0
        return math.exp(-0.5 * h_s / tau), math.exp(-h_s / tau)

    def step(self, h_s: float, n: int = 1, decay: tuple[float, float] | None = None) -> None:
        """Advance ``n`` RK4 steps of ``h_s`` seconds with the current fin command held.

        Everything is local floats inside the loop: this is the SITL's hot path.
        """
        e_half, e_full = self.fin_decay(h_s) if decay is None else decay
        k = self.k
        i11, i12, i21, i22 = k.i11, k.i12, k.i21, k.i22
        z_w, z_q, z_ww, z_fin, z_bg, z_qq = k.z_w, k.z_q, k.z_ww, k.z_fin, k.z_bg, k.z_qq
        m_w, m_q, m_ww, m_qq, m_fin, m_th, m_wq = (
            k.m_w,
            k.m_q,
            k.m_ww,
            k.m_qq,
            k.m_fin,
            k.m_theta,
            k.m_wq,
        )
        u, cx, cz = k.u_mps, k.cx_mps, k.cz_mps
        sin, cos = math.sin, math.cos
        h2 = 0.5 * h_s
        h6 = h_s / 6.0
        cmd = self.fin_cmd_rad
        w, q, z, th, x, fin = (
            self.w_mps,
            self.q_radps,
            self.z_m,
            self.theta_rad,
            self.x_m,
            self.fin_rad,
        )
        for _ in range(n):
            d = fin - cmd
            f1 = fin
            f2 = cmd + d * e_half
            f4 = cmd + d * e_full
            # stage 1
            s = sin(th)
            c = cos(th)
            aw = w if w >= 0.0 else -w
            aq = q if q >= 0.0 else -q
            hv = z_w * w + z_q * q + z_ww * w * aw + z_qq * q * q + z_fin * f1 + z_bg * c
            pm = m_w * w + m_q * q + m_ww * w * aw + m_qq * q * aq + m_wq * w * q
            pm += m_fin * f1 + m_th * s
            k1w = i11 * hv + i12 * pm
            k1q = i21 * hv + i22 * pm
            k1z = w * c - u * s + cz
            k1t = q
            k1x = u * c + w * s + cx
            # stage 2
            w2 = w + h2 * k1w
            q2 = q + h2 * k1q
            t2 = th + h2 * k1t
            s = sin(t2)
            c = cos(t2)
            aw = w2 if w2 >= 0.0 else -w2
            aq = q2 if q2 >= 0.0 else -q2
            hv = z_w * w2 + z_q * q2 + z_ww * w2 * aw + z_qq * q2 * q2 + z_fin * f2 + z_bg * c
            pm = m_w * w2 + m_q * q2 + m_ww * w2 * aw + m_qq * q2 * aq + m_wq * w2 * q2
            pm += m_fin * f2 + m_th * s
            k2w = i11 * hv + i12 * pm
            k2q = i21 * hv + i22 * pm
            k2z = w2 * c - u * s + cz
            k2t = q2
            k2x = u * c + w2 * s + cx
            # stage 3
            w3 = w + h2 * k2w
            q3 = q + h2 * k2q
            t3 = th + h2 * k2t
            s = sin(t3)
            c = cos(t3)
            aw = w3 if w3 >= 0.0 else -w3
            aq = q3 if q3 >= 0.0 else -q3
            hv = z_w * w3 + z_q * q3 + z_ww * w3 * aw + z_qq * q3 * q3 + z_fin * f2 + z_bg * c
            pm = m_w * w3 + m_q * q3 + m_ww * w3 * aw + m_qq * q3 * aq + m_wq * w3 * q3
            pm += m_fin * f2 + m_th * s
            k3w = i11 * hv + i12 * pm
            k3q = i21 * hv + i22 * pm
            k3z = w3 * c - u * s + cz
            k3t = q3
            k3x = u * c + w3 * s + cx
            # stage 4
            w4 = w + h_s * k3w
            q4 = q + h_s * k3q
            t4 = th + h_s * k3t
            s = sin(t4)
            c = cos(t4)
            aw = w4 if w4 >= 0.0 else -w4
            aq = q4 if q4 >= 0.0 else -q4
            hv = z_w * w4 + z_q * q4 + z_ww * w4 * aw + z_qq * q4 * q4 + z_fin * f4 + z_bg * c
            pm = m_w * w4 + m_q * q4 + m_ww * w4 * aw + m_qq * q4 * aq + m_wq * w4 * q4
            pm += m_fin * f4 + m_th * s
            k4w = i11 * hv + i12 * pm
            k4q = i21 * hv + i22 * pm
            k4z = w4 * c - u * s + cz
            k4t = q4
            k4x = u * c + w4 * s + cx
            # combine
            w += h6 * (k1w + 2.0 * (k2w + k3w) + k4w)
            q += h6 * (k1q + 2.0 * (k2q + k3q) + k4q)
            z += h6 * (k1z + 2.0 * (k2z + k3z) + k4z)
            th += h6 * (k1t + 2.0 * (k2t + k3t) + k4t)
            x += h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
            fin = f4
        self.w_mps, self.q_radps, self.z_m, self.theta_rad, self.x_m, self.fin_rad = (
            w,
            q,
            z,
            th,
            x,
            fin,
        )

    def state(self) -> tuple[float, float, float, float, float]:
        """(w, q, z, theta, fin) now."""
        return self.w_mps, self.q_radps, self.z_m, self.theta_rad, self.fin_rad

    def depth_rate_mps(self) -> float:
        """z_dot now (earth frame, down +), including the vertical current."""
        return (
            self.w_mps * math.cos(self.theta_rad)
            - self.k.u_mps * math.sin(self.theta_rad)
            + self.k.cz_mps
        )
