"""The authority verdict where the response regression cannot see: a fin held at its stop
(no fin motion to regress on) and too little speed for the fin to act.

Synthetic samples first (the rule itself), then the closed loop in-process (the bundled
plant, asmc at 20 Hz; the same cases over MAVLink are tests/e2e/test_authority_mavlink.py,
the figures in docs/authority.md and bench/authority_envelope.py).
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from autopilot.control.authority import AuthorityConfig, AuthorityMonitor, AuthoritySample
from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from auv_lab.closed_loop import run_closed_loop
from sitl.scenario import scenario_from_mapping
from sitl.vehicle_config import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle(ROOT / "config" / "vehicles" / "remus100.yaml")
T = 0.05
ROW = (1.0 - T * 0.36, -T * 0.704, -T * 1.661)  # nominal REMUS at 1.5 m/s
LIM = math.radians(20.0)


def _at_stop(accel: float, theta0: float = 0.0, n: int = 60, fin: float = LIM, seed: int = 1):
    """The law at +fin (nose-down) ``n`` ticks while the vehicle's pitch acceleration is
    ``accel`` (rad/s^2, nose-up positive: negative is the fin's way); gyro noise."""
    rng = random.Random(seed)
    mon = AuthorityMonitor(AuthorityConfig())
    q, th = 0.0, theta0
    out = []
    for _ in range(n):
        sample = AuthoritySample(q + rng.gauss(0, 0.005), th + rng.gauss(0, 0.001), fin, ROW,
                                 ROW[2], saturated=True, s=0.3)  # fmt: skip
        out.append(mon.step(sample, T))
        q += accel * T
        th += q * T
    return out


def test_a_fin_at_its_stop_with_no_pitch_response_is_lost_after_stop_response_s() -> None:
    sts = _at_stop(0.0)
    first = next(i for i, s in enumerate(sts) if s.health == "lost")
    assert first * T == pytest.approx(AuthorityConfig().stop_response_s, abs=T + 1e-9)
    assert "no pitch response" in sts[first].reason


def test_a_vehicle_accelerating_against_the_stop_away_from_level_is_lost() -> None:
    sts = _at_stop(+0.3)  # nose-down fin, the vehicle pitching up ever faster: a jam
    lost = [s for s in sts if s.health == "lost"]
    assert lost and "turns against it" in lost[0].reason


def test_a_fin_at_its_stop_that_moves_the_vehicle_its_way_stays_ok() -> None:
    assert all(s.health == "ok" for s in _at_stop(-0.1))  # 6 % of the nominal fin's


def test_a_steep_pitch_coming_back_against_the_stop_is_the_restoring_moment_not_a_fault() -> None:
    # pitched 30 deg down, nose-down fin held, the vehicle pitching back up towards level
    assert all(s.health == "ok" for s in _at_stop(+0.05, theta0=-0.52))


def test_a_steady_pitch_held_the_fins_way_at_its_stop_is_the_fin_working() -> None:
    # a slow plane diving at 30 deg with the fin at its stop, pitch and rate steady: the fin
    # is what holds that pitch (at 1.14 m/s it holds 27 deg in the nominal model)
    b1n = ROW[2] * (1.14 / 1.5) ** 2
    mon = AuthorityMonitor(AuthorityConfig())
    rng = random.Random(3)
    for _ in range(100):
        sample = AuthoritySample(rng.gauss(0, 0.005), -0.52 + rng.gauss(0, 0.001), LIM, ROW,
                                 b1n, saturated=True, s=0.3, nominal_a12=ROW[1],
                                 limit_rad=LIM)  # fmt: skip
        assert mon.step(sample, T).health == "ok"
    # the same stillness near level is a fin with no response
    mon = AuthorityMonitor(AuthorityConfig())
    sts = [mon.step(AuthoritySample(rng.gauss(0, 0.005), 0.02, LIM, ROW, b1n, saturated=True,
                                    s=0.3, nominal_a12=ROW[1], limit_rad=LIM), T)
           for _ in range(40)]  # fmt: skip
    assert sts[-1].health == "lost" and "no pitch response" in sts[-1].reason


def test_too_little_speed_for_the_fin_is_no_authority_and_it_follows_the_speed() -> None:
    a12 = ROW[1]

    def b1_at(speed: float) -> float:  # the nominal B1 grows as u0^2
        return ROW[2] * (speed / 1.5) ** 2

    def ticks(mon: AuthorityMonitor, speed: float, n: int) -> list:
        sample = AuthoritySample(0.0, 0.0, LIM, ROW, b1_at(speed), saturated=True, s=1.0,
                                 nominal_a12=a12, limit_rad=LIM)  # fmt: skip
        return [mon.step(sample, T) for _ in range(n)]

    # the fin at 20 deg holds 10 deg of pitch against the restoring moment at 0.69 m/s
    assert ticks(AuthorityMonitor(AuthorityConfig()), 0.68, 1)[-1].health == "no_authority"
    assert ticks(AuthorityMonitor(AuthorityConfig()), 0.70, 1)[-1].health == "ok"
    mon = AuthorityMonitor(AuthorityConfig())
    slow = ticks(mon, 0.3, 200)  # 10 s at its stop with no response: not a latched lost
    assert {s.health for s in slow} == {"no_authority"}
    assert "holds 1.9 deg of pitch" in slow[-1].reason
    assert ticks(mon, 0.75, 5)[-1].health == "no_authority"  # 11.8 deg: within the hysteresis
    assert ticks(mon, 0.8, 1)[-1].health == "ok"  # 13.4 deg: authority again


# -- the closed loop ----------------------------------------------------------------------
def _run(events: list, speed: float, depth: float, duration: float, seed: int = 1):
    data = {
        "duration_s": duration,
        "initial": {"depth_m": depth, "speed_mps": speed},
        "events": [{"time_s": 0.0, "kind": "depth_target", "depth_m": depth}, *events],
    }
    ctl = make_controller(ControlConfig(), "asmc")
    states: list = []
    res = run_closed_loop(
        ctl, VEHICLE.plant, VEHICLE.sensors, scenario_from_mapping(data, "case"), seed, 20.0,
        lambda t, c: states.append((t, c.authority.status())),
    )  # fmt: skip
    return res.columns, states


def _first(states, health: str = "lost") -> float | None:
    return next((t for t, s in states if s.health == health), None)


JAM_S = 14.3


def hold_jam_events(nudge_m: float) -> list[dict]:
    """Holding 5 m, the vehicle moved ``nudge_m`` (down +) at 14 s; 0.3 s later, while
    the fin corrects it (nose-up after a push down, nose-down after a push up), the plane
    jams where it stands (``fin_stuck`` without an angle)."""
    return [{"time_s": 14.0, "kind": "displace_depth", "delta_m": nudge_m},
            {"time_s": JAM_S, "kind": "fin_stuck"}]  # fmt: skip


@pytest.mark.timeout(300)
@pytest.mark.parametrize("speed", [1.25, 1.5, 2.0])
def test_a_fin_jammed_where_it_stands_during_a_hold_is_lost_within_3_s_either_side(
    speed: float,
) -> None:
    """Jammed nose-up and nose-down (:func:`hold_jam_events`), 2 noise seeds each: never
    before the jam, within 3 s of it."""
    found = {}
    for nudge in (0.5, -0.5):
        for seed in (1, 2):
            cols, states = _run(hold_jam_events(nudge), speed, 5.0, 25.0, seed)
            fin = cols["elevator_cmd_rad"][round(JAM_S / T) - 1]
            assert (fin < 0.0) == (nudge > 0.0), fin  # jammed on the side the nudge chose
            t = _first(states)
            found[nudge, seed] = None if t is None else round(t - JAM_S, 2)
    print(f"\nhold jam at {speed} m/s: detection after the jam (s) {found}")
    assert all(v is not None and 0.0 <= v <= 3.0 for v in found.values()), found


@pytest.mark.timeout(300)
def test_a_fin_jammed_where_it_stands_during_the_dive_is_lost() -> None:
    """The paper dive (0 -> 10 m, 1.5 m/s), the plane jammed 2, 5 or 8 s into it."""
    found = {}
    for at in (2.0, 5.0, 8.0):
        _, states = _run([{"time_s": 0.0, "kind": "depth_target", "depth_m": 10.0},
                          {"time_s": at, "kind": "fin_stuck"}], 1.5, 0.0, at + 10.0)  # fmt: skip
        t = _first(states)
        found[at] = None if t is None else round(t - at, 2)
    print(f"\ndive jam: detection after the jam (s) {found}")
    assert all(v is not None and 0.0 <= v <= 5.0 for v in found.values()), found


@pytest.mark.timeout(120)
def test_a_fin_disconnected_from_the_start_while_holding_a_shallow_depth_is_lost() -> None:
    _, states = _run([{"time_s": 0.0, "kind": "fin_disconnected"}], 1.5, 2.0, 20.0)
    t = _first(states)
    print(f"\ndisconnected from the start at 2 m: lost at {t} s")
    assert t is not None and t <= 5.0
    assert "fin at its stop" in next(s for _, s in states if s.health == "lost").reason


@pytest.mark.timeout(120)
def test_at_0_m_s_the_monitor_says_no_authority_from_the_first_tick_and_never_lost() -> None:
    _, states = _run([], 0.0, 5.0, 60.0)
    assert {s.health for _, s in states[1:]} == {"no_authority"}
