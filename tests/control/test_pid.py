"""Cascaded PID baseline: signs, anti-windup, reset, and a stable depth hold on the model."""

from __future__ import annotations

import math

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.model import VehicleNominal, nominal_params
from autopilot.control.types import Measurement

T = 0.05


def m(depth: float, pitch: float = 0.0, rate: float = 0.0) -> Measurement:
    return Measurement(depth, pitch, rate, 0.0, 1.5)


def test_deeper_target_commands_nose_down() -> None:
    pid = make_controller(ControlConfig(), "pid")
    for _ in range(20):  # the reference pitches over within its acceleration limit
        u = pid.step(m(0.0), 10.0, T)
        assert u > 0.0  # positive stern plane = nose down for REMUS
    assert pid.status().ref_pitch_rad < 0.0


def test_integrators_do_not_wind_up_while_saturated() -> None:
    cfg = ControlConfig()
    pid = make_controller(cfg, "pid")
    for _ in range(2000):  # 100 s stuck far from target, everything saturated
        u = pid.step(m(0.0), 50.0, T)
    assert abs(u) == cfg.law.elevator_limit_rad
    assert pid._iz == 0.0  # the reference cruises at the pitch limit: no integration
    assert abs(pid._ith) <= cfg.pid.pitch_integral_limit_rad


def test_reset_clears_the_integrators() -> None:
    pid = make_controller(ControlConfig(), "pid")
    for _ in range(100):
        pid.step(m(9.5, 0.05), 10.0, T)
    assert pid._iz != 0.0
    pid.reset()
    assert pid._iz == 0.0 and pid._ith == 0.0


def test_holds_depth_on_the_linear_model_without_offset() -> None:
    p = nominal_params(VehicleNominal(), 1.5)
    pid = make_controller(ControlConfig(), "pid")
    q = th = 0.0
    z = 9.0
    for _ in range(int(120 / T)):
        u = pid.step(m(z, th, q), 10.0, T)
        qd = p.alpha_q * q + p.alpha_th * th + p.beta * u
        z += T * (-1.5 * math.sin(th) + 0.05)  # with a 0.05 m/s vertical drift
        th += T * q
        q += T * qd
    assert abs(z - 10.0) < 0.02
