"""In-process closed loop: the SITL :class:`~sitl.simulation.Simulation` and a controller,
tick by tick, no MAVLink. Returns flight-record-like columns (docs/contracts.md section 5)
so :func:`auv_lab.metrics.compute_metrics` reads it exactly as a service record.

Per tick (period ``T``): read the sensors, hand the controller a
:class:`~autopilot.control.types.Measurement` (a dropped sensor is NaN, so the
controller's safe path is exercised), send its command, advance the plant ``T``.
``elevator_applied_rad`` is the servo command the vehicle reports (SERVO_OUTPUT_RAW),
as the service sees it. Scenario ``depth_target`` events set the target, as the
MAVLink endpoint would forward them.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.control.model import ContinuousParams, paper_from_continuous
from autopilot.control.types import Controller, Measurement
from sitl.scenario import Scenario, disturbance_times_s, scenario_from_mapping
from sitl.simulation import Simulation
from sitl.vehicle_config import PlantConfig, SensorConfig

#: Hydrodynamic coefficients of the plant (the ones a +-x % variation scales).
HYDRO_FIELDS: tuple[str, ...] = (
    "z_wdot_kg",
    "z_qdot_kg_m_per_radian",
    "m_wdot_kg_m",
    "m_qdot_kg_m2_per_radian",
    "z_uw_kg_per_m",
    "z_uq_kg_per_radian",
    "m_uw_kg",
    "m_uq_kg_m_per_radian",
    "z_uu_delta_kg_per_m_radian",
    "m_uu_delta_kg_per_radian",
    "z_ww_kg_per_m",
    "m_ww_kg",
    "m_qq_kg_m2_per_radian2",
)


@dataclass(frozen=True)
class LoopResult:
    """Columns (numpy arrays, one entry per tick) and the scenario's event times."""

    columns: dict[str, np.ndarray]
    event_times_s: tuple[float, ...]


def _num(x: float | None) -> float:
    return math.nan if x is None else float(x)


def run_closed_loop(
    controller: Controller,
    plant: PlantConfig,
    sensors: SensorConfig,
    scenario: Scenario,
    seed: int,
    tick_hz: float = 20.0,
    before_step: Callable[[float, Controller], None] | None = None,
    observe: Callable[[Simulation], None] | None = None,
) -> LoopResult:
    """Run ``scenario`` to its end with ``controller`` ticking at ``tick_hz``.

    ``before_step(t_s, controller)``, if given, is called every tick just before the
    controller's step (a test hook: a mid-run ``reset()`` as the service does on a
    failsafe resume, or a live ``reconfigure()`` as a PARAM_SET does).
    ``observe(sim)``, if given, is called once with the simulation before the first tick:
    how an oracle (:mod:`auv_lab.oracle`) binds to the truth it reads. No real controller
    does.
    """
    dt = 1.0 / tick_hz
    sim = Simulation(plant, sensors, scenario, seed)
    if observe is not None:
        observe(sim)
    controller.reset()
    target = math.nan
    cols: dict[str, list[float]] = defaultdict(list)
    n_ticks = round(scenario.duration_s * tick_hz)
    for _ in range(n_ticks):
        for ev in sim.take_events():
            if ev.kind == "depth_target":
                target = float(ev.params["depth_m"])
        sensed = sim.sense()
        meas = Measurement(
            depth_m=_num(sensed.depth_m),
            pitch_rad=_num(sensed.pitch_rad),
            pitch_rate_radps=_num(sensed.pitch_rate_radps),
            elevator_applied_rad=sensed.fin_cmd_rad,
            speed_mps=sensed.speed_mps,
        )
        if before_step is not None:
            before_step(sensed.time_s, controller)
        u = controller.step(meas, target, dt)
        st = controller.status()
        truth = sim.truth()
        row = {
            "t_s": sensed.time_s,
            "depth_m": meas.depth_m,
            "pitch_rad": meas.pitch_rad,
            "pitch_rate_radps": meas.pitch_rate_radps,
            "target_depth_m": target,
            "ref_depth_m": st.ref_depth_m,
            "ref_pitch_rad": st.ref_pitch_rad,
            "elevator_cmd_rad": u,
            "elevator_applied_rad": meas.elevator_applied_rad,
            "s": st.s,
            "integral": st.integral,
            "saturated": float(st.saturated),
            "a1": st.a1,
            "a2": st.a2,
            "b": st.b,
            "pred_error": st.pred_error,
            "drift_mps": st.drift_mps,
            "true_depth_m": truth["depth_m"],
            "true_pitch_rad": truth["pitch_rad"],
        }
        true_cont = ContinuousParams(truth["alpha_q"], truth["alpha_th"], truth["beta"])
        row["true_a1"], row["true_a2"], row["true_b"] = paper_from_continuous(true_cont, dt)
        for k, v in row.items():
            cols[k].append(v)
        sim.command_fin(u)
        sim.advance(dt)
    columns = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    return LoopResult(columns, disturbance_times_s(scenario))


def paper_scenario(duration_s: float = 50.0, noise: bool = True) -> Scenario:
    """The paper's scenario (config/scenarios/paper.yaml, restated so tests need no file)."""
    return scenario_from_mapping(
        {
            "name": "paper",
            "duration_s": duration_s,
            "noise": noise,
            "initial": {"depth_m": 0.0, "pitch_rad": 0.0, "speed_mps": 1.5},
            "events": [
                {"time_s": 0.0, "kind": "depth_target", "depth_m": 10.0},
                {"time_s": 0.0, "kind": "buoyancy", "net_buoyancy_n": 2.0},
                {"time_s": 0.0, "kind": "current", "vertical_mps": 0.1, "horizontal_mps": 0.0},
                {"time_s": 25.0, "kind": "scale_coefficients", "factor": 1.25},
                {"time_s": 25.0, "kind": "displace_depth", "delta_m": 0.5},
            ],
        },
        "<paper>",
    )


@dataclass(frozen=True)
class Variation:
    """One Monte Carlo draw: per-coefficient factors, net buoyancy and speed."""

    factors: Mapping[str, float]
    net_buoyancy_n: float
    speed_mps: float


def draw_variation(
    rng: random.Random,
    coef_spread: float = 0.4,
    buoyancy_spread_n: float = 5.0,
    speed_range_mps: tuple[float, float] = (1.0, 2.0),
) -> Variation:
    """Each hydrodynamic coefficient times U(1-x, 1+x); buoyancy U(-b, b) N; speed U(lo, hi)."""
    factors = {f: rng.uniform(1.0 - coef_spread, 1.0 + coef_spread) for f in HYDRO_FIELDS}
    return Variation(
        factors=factors,
        net_buoyancy_n=rng.uniform(-buoyancy_spread_n, buoyancy_spread_n),
        speed_mps=rng.uniform(*speed_range_mps),
    )


def varied_case(
    base: PlantConfig, var: Variation, duration_s: float = 50.0
) -> tuple[PlantConfig, Scenario]:
    """The paper scenario on a plant varied by ``var`` (buoyancy and speed as events/initial)."""
    changes: dict[str, Any] = {f: getattr(base, f) * k for f, k in var.factors.items()}
    plant = dataclasses.replace(base, **changes)
    sc = paper_scenario(duration_s)
    events = []
    for e in sc.events:
        if e.kind == "buoyancy":
            e = dataclasses.replace(e, params={"net_buoyancy_n": var.net_buoyancy_n})
        events.append(e)
    initial = dataclasses.replace(sc.initial, speed_mps=var.speed_mps)
    return plant, dataclasses.replace(sc, events=tuple(events), initial=initial)
