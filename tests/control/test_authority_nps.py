"""The run at the stop on a weak fin: the NPS AUV II (12x less pitch acceleration per rad
of fin than REMUS) waits until a nominal fin would have shown, so its healthy slow dives
are not called ``lost`` and a jam is still found.

Synthetic samples first (the nominal pitch-only model with a fin of a given effectiveness
at its stop), then the closed loop in-process (config/vehicles/nps-auv2.yaml with the
service config config/autopilot-nps-auv2.yaml, asmc at 20 Hz; docs/authority.md).
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from autopilot.config import load
from autopilot.control.authority import AuthorityConfig, AuthorityMonitor, AuthoritySample
from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.model import VehicleNominal, nominal_params, row_from_continuous
from auv_lab.authority_check import false_alarms
from auv_lab.closed_loop import run_closed_loop
from sitl.scenario import scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
NPS_FILE = ROOT / "config" / "vehicles" / "nps-auv2.yaml"
NPS = load_vehicle(NPS_FILE)
NPS_CFG = load(ROOT / "config" / "autopilot-nps-auv2.yaml").control
T = 0.05
LIM = math.radians(20.0)
AUTH = AuthorityConfig()


def _at_stop(vehicle: VehicleNominal, speed: float, kappa: float, n: int, seed: int = 1):
    """The law at +20 deg (nose-down) ``n`` ticks on the vehicle's nominal pitch-only model
    whose fin acts with ``kappa`` of its nominal effectiveness, from rest; gyro and
    attitude noise. The monitor is given the nominal row (``A11, A12, B1``)."""
    a11, a12, b1 = row_from_continuous(nominal_params(vehicle, speed), T)
    rng = random.Random(seed)
    mon = AuthorityMonitor(AUTH)
    q = th = 0.0
    out = []
    for _ in range(n):
        sample = AuthoritySample(q + rng.gauss(0, 0.005), th + rng.gauss(0, 0.0017), LIM,
                                 (a11, a12, b1), b1, saturated=True, s=0.3, nominal_a12=a12,
                                 limit_rad=LIM, nominal_a11=a11)  # fmt: skip
        out.append(mon.step(sample, T))
        q, th = a11 * q + a12 * th + kappa * b1 * LIM, th + T * q
    return out


def _first(states, health: str = "lost") -> float | None:
    return next((k * T for k, s in enumerate(states) if s.health == health), None)


def test_a_weak_healthy_fin_at_its_stop_is_not_lost_before_a_nominal_fin_would_show() -> None:
    # NPS at 1.1 m/s, a plant at half the nominal fin: after stop_response_s it has moved
    # neither the pitch nor the rate beyond the tolerances, yet it is working
    sts = _at_stop(NPS_CFG.vehicle, 1.1, 0.5, 160)
    at_1s = sts[round(AUTH.stop_response_s / T)]
    assert at_1s.stop_pitch_toward_rad < AUTH.stop_pitch_tolerance_rad
    assert at_1s.stop_rate_toward_radps < AUTH.stop_rate_tolerance_radps
    assert {s.health for s in sts} == {"ok"}


def test_a_dead_weak_fin_at_its_stop_is_lost_once_a_nominal_fin_would_have_shown() -> None:
    sts = _at_stop(NPS_CFG.vehicle, 1.1, 0.0, 160)
    t = _first(sts)
    print(f"\ndead NPS fin at its stop, 1.1 m/s: lost after {t} s")
    assert t is not None and AUTH.stop_response_s + 0.5 < t < 4.0
    lost = next(s for s in sts if s.health == "lost")
    assert "no pitch response" in lost.reason and "a nominal fin" in lost.reason


def test_on_remus_the_run_at_the_stop_is_judged_after_stop_response_s() -> None:
    # a nominal REMUS fin shows within a few tenths of a second even at 1.0 m/s
    for speed in (1.0, 1.5):
        t = _first(_at_stop(ControlConfig().vehicle, speed, 0.0, 60))
        assert t == pytest.approx(AUTH.stop_response_s, abs=T + 1e-9), speed


# -- the closed loop ----------------------------------------------------------------------
JAM_S = 14.3


def _hold_jam(speed: float, nudge_m: float, seed: int):
    """Holding 5 m, pushed ``nudge_m`` (down +) at 14 s; the plane jams where it stands
    0.3 s later, while the law corrects the push (``fin_stuck`` without an angle)."""
    events = [{"time_s": 0.0, "kind": "depth_target", "depth_m": 5.0},
              {"time_s": 14.0, "kind": "displace_depth", "delta_m": nudge_m},
              {"time_s": JAM_S, "kind": "fin_stuck"}]  # fmt: skip
    data = {"duration_s": 26.0, "initial": {"depth_m": 5.0, "speed_mps": speed}, "events": events}
    ctl = make_controller(NPS_CFG, "asmc")
    states: list = []
    res = run_closed_loop(
        ctl, NPS.plant, NPS.sensors, scenario_from_mapping(data, "nps-jam"), seed, 20.0,
        lambda t, c: states.append((t, c.authority.status())),
    )  # fmt: skip
    return res.columns, states


@pytest.mark.timeout(300)
@pytest.mark.parametrize("speed", [1.5, 2.0])
def test_a_fin_jammed_during_a_hold_on_the_nps_vehicle_is_lost(speed: float) -> None:
    """Jammed during the correction of a push down and of a push up, 2 noise seeds each:
    never before the jam, found within 6 s of it (the weak fin pitches the vehicle slowly;
    the law reaches its other stop 2-3 s after the jam, and a nominal fin would show
    1.5-2 s later)."""
    found = {}
    for nudge in (0.5, -0.5):
        for seed in (1, 2):
            _, states = _hold_jam(speed, nudge, seed)
            t = next((t for t, s in states if s.health == "lost"), None)
            found[nudge, seed] = None if t is None else round(t - JAM_S, 2)
    print(f"\nNPS hold jam at {speed} m/s: detection after the jam (s) {found}")
    assert all(v is not None and 0.0 <= v <= 6.0 for v in found.values()), found


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_no_alarm_across_100_varied_nps_plants() -> None:
    """The NPS Monte Carlo family (coefficients +-40 %, net buoyancy +-5 N, 1-2 m/s, the
    paper scenario), asmc: healthy plants whose slow dives start with the fin at its stop
    for seconds are never ``lost``."""
    alarms, degraded = false_alarms(100, 7, NPS_CFG, "asmc", NPS_FILE)
    print(f"\nover 100 NPS plants: {len(alarms)} lost {alarms}, {degraded} ever degraded")
    assert alarms == []
