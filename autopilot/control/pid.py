"""The cascaded PID baseline: depth PID -> pitch reference -> pitch PID -> elevator.

As field teams run it (ArduSub, MOOS-IvP pMarinePID, DUNE): conditional-integration
anti-windup on both loops, derivative on measured rates, never on the error. Two choices
(:class:`PidConfig`) make it a baseline worth beating: ``reference: governor`` flies it
behind the sliding controllers' reference governor, with the model's fin feed-forward, and
``gains: model`` places its gains from the nominal model at the measured speed (the pitch
mode at a double pole ``-pitch_bandwidth_radps``, the depth loop at
``depth_bandwidth_radps``); ``step`` and ``fixed`` are the raw target and the declared
gains. Signs: a deeper target needs nose-down (``theta_ref < 0``), and nose-down a positive
stern plane (``M_delta < 0``). The gain formulas and the sweep: docs/control.md section 7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from autopilot.control.governor import ReferenceGovernor
from autopilot.control.model import model_speed, nominal_params
from autopilot.control.types import ControlStatus, Measurement, clamp, finite_inputs
from auv_common.settings import param

if TYPE_CHECKING:
    from autopilot.control.config import ControlConfig


@dataclass(frozen=True)
class PidConfig:
    """Cascaded PID baseline: depth PID -> pitch reference (clamped) -> pitch PID -> elevator.

    As ArduSub, MOOS-IvP pMarinePID and DUNE: conditional-integration anti-windup on
    both loops, derivative on measurement (pitch rate, depth rate from pitch and speed).
    """

    depth_kp_radpm: float = param(
        0.12, mavlink="DEPTH_KP", lo=0.0, hi=10.0, unit="rad/m", doc="depth P"
    )
    depth_ki_radpms: float = param(
        0.01, mavlink="DEPTH_KI", lo=0.0, hi=10.0, unit="rad/(m s)", doc="depth I"
    )
    depth_kd_radspm: float = param(
        0.1,
        mavlink="DEPTH_KD",
        lo=0.0,
        hi=10.0,
        unit="rad s/m",
        doc="depth D (on measured depth rate)",
    )
    depth_integral_limit_rad: float = param(
        math.radians(10.0),
        mavlink="DEP_INT_LIM",
        lo=0.0,
        hi=1.0,
        unit="rad",
        doc="clamp on the depth I contribution",
    )
    depth_integral_zone_m: float = param(
        1.0,
        mavlink="DEP_INT_ZONE",
        lo=0.0,
        hi=1e3,
        unit="m",
        doc="integrate depth error only within this band",
    )
    pitch_max_rad: float = param(
        math.radians(30.0),
        mavlink="PITCH_MAX",
        lo=math.radians(1.0),
        hi=math.radians(60.0),
        unit="rad",
        doc="clamp on the pitch reference",
    )
    pitch_kp: float = param(3.0, mavlink="PITCH_KP", lo=0.0, hi=50.0, unit="rad/rad", doc="pitch P")
    pitch_ki_per_s: float = param(
        0.1, mavlink="PITCH_KI", lo=0.0, hi=50.0, unit="1/s", doc="pitch I"
    )
    pitch_kd_s: float = param(
        0.6, mavlink="PITCH_KD", lo=0.0, hi=50.0, unit="s", doc="pitch D (on pitch rate)"
    )
    pitch_integral_limit_rad: float = param(
        math.radians(10.0),
        mavlink="PIT_INT_LIM",
        lo=0.0,
        hi=1.0,
        unit="rad",
        doc="clamp on the pitch I contribution",
    )
    reference: str = param(
        "governor",
        mavlink="REFERENCE",
        choices=("governor", "step"),
        doc="governor: track the reference governor's (q_r, theta_r, z_r), as the sliding "
        "controllers do, with the model's fin feed-forward; step: the raw target",
    )
    gains: str = param(
        "model",
        mavlink="GAINS",
        choices=("model", "fixed"),
        doc="model: pitch and depth gains placed from the nominal model at the measured speed "
        "(pitch_bandwidth_radps, depth_bandwidth_radps); fixed: the declared kp/ki/kd",
    )
    pitch_bandwidth_radps: float = param(
        3.0,
        mavlink="PIT_BW",
        lo=0.05,
        hi=20.0,
        unit="rad/s",
        doc="gains model: double pole of the pitch loop",
    )
    depth_bandwidth_radps: float = param(
        0.8,
        mavlink="DEP_BW",
        lo=0.01,
        hi=10.0,
        unit="rad/s",
        doc="gains model: depth loop rate (P w_z/u0, I w_z^2/(4 u0): double pole at -w_z/2)",
    )
    feedforward: bool = param(
        True,
        mavlink="FEEDFORWARD",
        doc="reference governor: add the model's fin for the reference's pitch motion",
    )


def model_gains(
    alpha_q: float,
    alpha_th: float,
    beta: float,
    speed_mps: float,
    pitch_bw: float,
    depth_bw: float,
) -> tuple[float, float, float, float]:
    """``(pitch kp, pitch kd, depth kp, depth ki)`` placing the poles (module docstring)."""
    kp = -(pitch_bw * pitch_bw + alpha_th) / beta
    kd = -(2.0 * pitch_bw + alpha_q) / beta
    kz = depth_bw / speed_mps
    kiz = depth_bw * depth_bw / (4.0 * speed_mps)
    return max(kp, 0.0), max(kd, 0.0), kz, kiz


class CascadedPid:
    """Depth PID -> pitch reference (clamped) -> pitch PID -> elevator, anti-windup."""

    name = "pid"

    def __init__(self, cfg: ControlConfig) -> None:
        self.cfg = cfg
        self.governor = ReferenceGovernor(cfg.governor)
        self.reset()

    def reset(self) -> None:
        """Integrators to zero, the reference forgotten."""
        self._iz = 0.0
        self._ith = 0.0
        self.governor.reset()
        self._status = ControlStatus(controller=self.name, elevator_cmd_rad=0.0)

    def reconfigure(self, cfg: ControlConfig) -> None:
        """New gains and limits live; integrators kept (re-clamped to the new limits)."""
        self.cfg = cfg
        self.governor.reconfigure(cfg.governor)
        self._iz = clamp(self._iz, cfg.pid.depth_integral_limit_rad)
        self._ith = clamp(self._ith, cfg.pid.pitch_integral_limit_rad)

    def status(self) -> ControlStatus:
        """Internals after the last step."""
        return self._status

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        """Elevator command (rad) for this tick."""
        law = self.cfg.law
        if not finite_inputs(meas, target_depth_m, dt_s):
            self._status = ControlStatus(
                controller=self.name, elevator_cmd_rad=law.safe_elevator_rad, safe=True
            )
            return law.safe_elevator_rad
        c = self.cfg.pid
        t = dt_s
        u0 = model_speed(self.cfg.vehicle, meas.speed_mps)
        p = nominal_params(self.cfg.vehicle, u0)
        lim = law.elevator_limit_rad
        if c.gains == "model":
            kp, kd, kz, kiz = model_gains(
                p.alpha_q, p.alpha_th, p.beta, u0, c.pitch_bandwidth_radps,
                c.depth_bandwidth_radps,
            )  # fmt: skip
            kdz = 0.0
        else:
            kp, kd, kz, kiz, kdz = (
                c.pitch_kp, c.pitch_kd_s, c.depth_kp_radpm, c.depth_ki_radpms, c.depth_kd_radspm
            )  # fmt: skip
        ff = 0.0
        if c.reference == "governor":
            gov = self.governor
            if not gov.started:
                gov.start(meas.depth_m, meas.pitch_rad, meas.pitch_rate_radps)
            gov.leash(meas.depth_m, target_depth_m)
            z_r, th_r, q_r = gov.z_m, gov.theta_rad, gov.q_radps
            acc = self.cfg.governor.fin_authority_fraction * abs(p.beta) * lim
            acc = acc if acc > 0.0 else math.inf
            nxt = gov.advance(target_depth_m, u0, t, 0.0, acc, c.pitch_max_rad,
                              meas.depth_m - z_r)  # fmt: skip
            qdot_r = (nxt.q_radps - q_r) / t
            if c.feedforward:
                ff = (qdot_r - p.alpha_q * q_r - p.alpha_th * th_r) / p.beta
        else:
            z_r, th_r, q_r = target_depth_m, 0.0, 0.0
        ez = z_r - meas.depth_m
        zdot_err = -u0 * (math.sin(meas.pitch_rad) - math.sin(th_r))
        demand = kz * ez + self._iz - kdz * zdot_err
        th_ref_raw = th_r - demand
        th_ref = clamp(th_ref_raw, c.pitch_max_rad)
        clamp_ok = th_ref == th_ref_raw or (th_ref_raw - th_ref) * ez > 0.0
        cruising = c.reference == "governor" and self.governor.cruising  # pitch-limited dive
        if clamp_ok and not cruising and abs(ez) < c.depth_integral_zone_m:
            # integrate unless the pitch clamp is active and integrating would deepen it
            self._iz = clamp(self._iz + kiz * ez * t, c.depth_integral_limit_rad)
        eth = meas.pitch_rad - th_ref
        u_raw = ff + kp * eth + self._ith + kd * (meas.pitch_rate_radps - q_r)
        u = clamp(u_raw, lim)
        if u == u_raw or (u_raw - u) * eth < 0.0:
            self._ith = clamp(self._ith + c.pitch_ki_per_s * eth * t, c.pitch_integral_limit_rad)
        if not math.isfinite(u):
            u = law.safe_elevator_rad
        self._status = ControlStatus(
            controller=self.name,
            elevator_cmd_rad=u,
            ref_depth_m=z_r,
            ref_pitch_rad=th_ref,
            ref_pitch_rate_radps=q_r,
            integral=self._iz,
            saturated=u != u_raw,
        )
        return u
