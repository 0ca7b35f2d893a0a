"""The Simulation facade: events at their time, fixed physics grid, truth, faults, seeds."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from sitl.scenario import load_scenario, scenario_from_mapping
from sitl.simulation import TRUTH_FIELDS, Simulation
from sitl.vehicle_config import PlantConfig, SensorConfig

ROOT = Path(__file__).resolve().parents[2]
PLANT = PlantConfig()
SENSORS = SensorConfig()


def _sim(events: list[dict[str, Any]], seed: int = 1, **head: Any) -> Simulation:
    data: dict[str, Any] = {"duration_s": 10.0, "initial": {"depth_m": 5.0}, "events": events}
    data.update(head)
    return Simulation(PLANT, SENSORS, scenario_from_mapping(data, "test.yaml"), seed=seed)


def test_events_at_t0_fire_in_init_and_are_taken_once() -> None:
    sim = _sim([{"time_s": 0, "kind": "depth_target", "depth_m": 8.0}])
    evs = sim.take_events()
    assert [(e.kind, e.params["depth_m"]) for e in evs] == [("depth_target", 8.0)]
    assert sim.take_events() == []
    assert sim.truth()["target_depth_m"] == 8.0


def test_off_grid_event_fires_exactly_at_its_time() -> None:
    sim = _sim([{"time_s": 1.2345, "kind": "displace_depth", "delta_m": 0.5}])
    rows: list[dict[str, float]] = []
    sim.advance(1.2, record=rows.append)
    assert sim.take_events() == []
    sim.advance(0.05, record=rows.append)
    (ev,) = sim.take_events()
    assert ev.time_s == 1.2345
    times = [r["t_s"] for r in rows]
    assert 1.2345 in times  # the step was split at the event time
    i = times.index(1.2345)
    jump = rows[i + 1]["depth_m"] - rows[i]["depth_m"]
    normal = rows[i]["depth_m"] - rows[i - 1]["depth_m"]
    assert jump == pytest.approx(0.5, abs=0.01) and abs(normal) < 0.01
    # the physics grid is kept: after the split, steps land on multiples of dt again
    assert rows[i + 1]["t_s"] == pytest.approx(1.235, abs=1e-12)
    assert sim.time_s == pytest.approx(1.25, abs=1e-12)


def test_event_on_a_frame_boundary_is_reported_after_the_frame_that_reaches_it() -> None:
    sim = _sim([{"time_s": 2.0, "kind": "set_speed", "speed_mps": 2.0}])
    for _ in range(39):
        sim.advance(0.05)
    assert sim.take_events() == [] and sim.sense().speed_mps == 1.5
    sim.advance(0.05)
    assert [e.kind for e in sim.take_events()] == ["set_speed"]
    assert sim.time_s == 2.0 and sim.sense().speed_mps == 2.0


def test_frames_keep_exact_time_and_one_record_per_physics_step() -> None:
    sim = _sim([])
    rows: list[dict[str, float]] = []
    for _ in range(20):
        sim.advance(0.05, record=rows.append)
    assert sim.time_s == 1.0
    assert len(rows) == 200 == sim.stats["physics_steps"]
    assert set(rows[0]) == set(TRUTH_FIELDS)


def test_one_long_advance_equals_many_frames_with_or_without_record() -> None:
    events = [
        {"time_s": 0.5, "kind": "scale_coefficients", "factor": 1.25},
        {"time_s": 0.77, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
    ]
    a, b = _sim(events), _sim(events)
    for sim in (a, b):
        sim.command_fin(0.1)
    a.advance(1.5)
    for _ in range(30):
        b.advance(0.05, record=lambda _row: None)
    ta, tb = a.truth(), b.truth()
    for key in ("depth_m", "pitch_rad", "pitch_rate_radps", "heave_mps", "fin_rad", "t_s"):
        assert ta[key] == pytest.approx(tb[key], rel=1e-12, abs=1e-14), key


def test_fin_commands_are_clamped_and_non_finite_ones_ignored_and_counted() -> None:
    sim = _sim([])
    sim.command_fin(0.1)
    sim.command_fin(math.nan)
    sim.command_fin(math.inf)
    assert sim.sense().fin_cmd_rad == pytest.approx(0.1)
    assert sim.stats["fin_nonfinite_ignored"] == 2
    sim.command_fin(1.0)
    assert sim.sense().fin_cmd_rad == pytest.approx(math.radians(20.0))
    sim.advance(1.0)
    assert sim.sense().fin_rad == pytest.approx(math.radians(20.0), rel=1e-3)


def test_truth_reports_the_continuous_model_at_scaled_coefficients_and_speed() -> None:
    sim = _sim(
        [
            {"time_s": 1.0, "kind": "scale_coefficients", "factor": 1.25},
            {"time_s": 2.0, "kind": "set_speed", "speed_mps": 2.0},
        ]
    )
    p = PLANT

    def expected(f: float, u: float) -> tuple[float, float, float]:
        iy = p.iyy_kg_m2 - f * p.m_qdot_kg_m2_per_radian
        return (
            f * p.m_uq_kg_m_per_radian * u / iy,
            -p.weight_n * p.zg_m / iy,
            f * p.m_uu_delta_kg_per_radian * u * u / iy,
        )

    for t_end, f, u in ((0.5, 1.0, 1.5), (1.5, 1.25, 1.5), (2.5, 1.25, 2.0)):
        sim.advance(t_end - sim.time_s)
        t = sim.truth()
        assert (t["alpha_q"], t["alpha_th"], t["beta"]) == pytest.approx(expected(f, u))
        assert t["coef_scale"] == f and t["surge_mps"] == u
    a_q, a_th, beta = expected(1.0, 1.5)
    # REMUS at 1.5 m/s: -2*1.5/8.33, -299*0.0196/8.33, -6.15*2.25/8.33
    assert a_q == pytest.approx(-0.3601, abs=1e-4) and beta == pytest.approx(-1.6612, abs=1e-4)
    assert a_th == pytest.approx(-0.7035, abs=1e-4)


def test_link_loss_window_and_done_flag() -> None:
    sim = _sim([{"time_s": 1.0, "kind": "link_loss", "duration_s": 0.5}], duration_s=2.0)
    sim.advance(0.95)
    assert sim.link_up
    sim.advance(0.05)
    assert not sim.link_up and sim.truth()["link_up"] == 0.0
    sim.advance(0.45)
    assert not sim.link_up
    sim.advance(0.05)
    assert sim.link_up and not sim.done
    sim.advance(0.5)
    assert sim.done


def test_same_seed_reproduces_the_run_and_another_seed_changes_only_the_noise() -> None:
    def run(seed: int) -> tuple[list[Any], dict[str, float]]:
        sim = _sim([{"time_s": 0, "kind": "depth_target", "depth_m": 5.0}], seed=seed)
        out = []
        for _ in range(40):
            m = sim.sense()
            out.append(m)
            sim.command_fin(0.5 * (m.pitch_rad or 0.0))
            sim.advance(0.05)
        return out, sim.truth()

    (sa, ta), (sb, tb), (sc, tc) = run(3), run(3), run(4)
    assert sa == sb and ta == tb
    assert sa[0] != sc[0]
    assert sa[0].depth_m == pytest.approx(sc[0].depth_m, abs=0.2)  # same vehicle, other noise
    assert ta["depth_m"] == pytest.approx(tc["depth_m"], abs=0.2)


def test_dropout_scenario_blanks_depth_and_attitude_for_two_seconds() -> None:
    sc = load_scenario(ROOT / "config" / "scenarios" / "dropout.yaml")
    (ev,) = [e for e in sc.events if e.kind == "sensor_dropout"]
    sim = Simulation(PLANT, SENSORS, sc, seed=1)
    states: list[tuple[float, bool]] = []
    while sim.time_s < ev.time_s + 3.0:
        m = sim.sense()
        states.append((sim.time_s, m.depth_m is None and m.pitch_rad is None))
        sim.advance(0.05)
    dropped = [t for t, d in states if d]
    assert dropped[0] == pytest.approx(ev.time_s)
    assert dropped[-1] == pytest.approx(ev.time_s + 2.0 - 0.05)
    assert len(dropped) == 40
    assert sim.stats["samples_dropped"] == 2 * 40  # depth and attitude groups


def test_glitch_and_freeze_events_act_on_the_next_samples() -> None:
    sim = _sim(
        [
            {"time_s": 0.5, "kind": "sensor_glitch", "sensor": "depth", "magnitude": 3.0},
            {"time_s": 1.0, "kind": "sensor_freeze", "sensor": "attitude", "duration_s": 0.5},
        ],
        noise=False,
    )
    sim.advance(0.5)
    assert sim.sense().depth_m == pytest.approx(sim.truth()["depth_m"] + 3.0)
    assert sim.sense().depth_m == pytest.approx(sim.truth()["depth_m"])
    sim.command_fin(0.2)
    sim.advance(0.5)
    held = sim.sense().pitch_rad
    sim.advance(0.4)
    assert sim.sense().pitch_rad == held != sim.truth()["pitch_rad"]
    sim.advance(0.1)
    assert sim.sense().pitch_rad == pytest.approx(sim.truth()["pitch_rad"])


def test_buoyancy_and_vertical_current_events_move_a_passive_vehicle() -> None:
    # at rest: at speed the Munk moment turns a heave velocity into pitch (see test_plant)
    neutral = dataclasses.replace(PLANT, buoyancy_n=PLANT.weight_n)
    base = {"duration_s": 10.0, "noise": False, "initial": {"depth_m": 5.0, "speed_mps": 0.0}}

    def depth_after(events: list[dict[str, Any]]) -> float:
        sc = scenario_from_mapping({**base, "events": events}, "t.yaml")
        sim = Simulation(neutral, SENSORS, sc, seed=1)
        sim.advance(2.0)
        return sim.truth()["depth_m"]

    assert depth_after([]) == pytest.approx(5.0, abs=1e-12)
    sinking = depth_after([{"time_s": 0, "kind": "buoyancy", "net_buoyancy_n": -5.0}])
    assert sinking > 5.0 + 0.01
    drift = depth_after(
        [{"time_s": 0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0}]
    )
    assert drift == pytest.approx(5.2, abs=1e-9)


def test_every_truth_field_is_documented_in_the_model_page() -> None:
    doc = (ROOT / "docs" / "sitl-model.md").read_text()
    missing = [k for k in TRUTH_FIELDS if f"| `{k}` |" not in doc]
    assert not missing


def test_physics_rate_that_does_not_divide_the_frame_still_lands_on_frame_times() -> None:
    def run(physics_hz: float) -> Simulation:
        plant = dataclasses.replace(PLANT, physics_hz=physics_hz)
        sc = scenario_from_mapping({"duration_s": 5.0, "initial": {"depth_m": 5.0}}, "t.yaml")
        sim = Simulation(plant, SENSORS, sc, seed=1)
        for i in range(20):
            sim.command_fin(0.05 if i % 2 else -0.05)  # a new command every frame
            sim.advance(0.05)
        return sim

    odd, even = run(256.0), run(200.0)
    assert odd.time_s == pytest.approx(1.0, abs=1e-12)
    assert odd.stats["physics_steps"] > 256  # steps split at frame boundaries
    for key in ("depth_m", "pitch_rad", "pitch_rate_radps", "fin_rad"):
        assert odd.truth()[key] == pytest.approx(even.truth()[key], abs=1e-7), key
