"""One campaign case: its draw, its plant and scenario, and its runs with every controller.

Case ``i``'s draw depends only on ``(seed, i)``: each quantity has its own random stream
seeded by ``(seed, i, crc32(name))``, so a case is the same whichever worker runs it, in
whatever order, and adding a quantity to the file does not change the others' draws.

:func:`run_case` is the Dask task (one case = one task): it never raises; a case that
fails (a plant that cannot be built, a run that raises, a process that exits) becomes
rows carrying the error, so a campaign never loses its other cases.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from autopilot.control.config import ControlConfig
from autopilot.control.factory import make_controller
from autopilot.control.types import Controller
from auv_common.settings import replace_path
from auv_lab.campaign.config import Campaign, Varied, dump_yaml, plain
from auv_lab.closed_loop import HYDRO_FIELDS, run_closed_loop
from auv_lab.metrics import Metrics
from auv_lab.spec import (
    CRITERIA,
    PlantSpec,
    fair_case,
    heave_coupling_ratio,
    pitch_limited_settling_s,
)
from sitl.scenario import Event, Scenario, disturbance_times_s
from sitl.simulation import Simulation
from sitl.vehicle_config import PlantConfig, SensorConfig

MODES = ("inprocess", "mavlink")
METRIC_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Metrics))


def _rng(seed: int, index: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, index, zlib.crc32(name.encode())])


def _sample(v: Varied, rng: np.random.Generator) -> Any:
    if v.dist == "constant":
        return v.args[0]
    if v.dist == "uniform":
        lo, hi = v.args
        if v.integer:
            return int(rng.integers(int(lo), int(hi) + 1))
        return float(rng.uniform(lo, hi))
    if v.dist == "normal":
        x = float(rng.normal(*v.args))
        lo = -math.inf if v.lo is None else v.lo
        hi = math.inf if v.hi is None else v.hi
        return min(max(x, lo), hi)
    return v.args[int(rng.integers(len(v.args)))]  # choice


def draw(campaign: Campaign, index: int, seed: int | None = None) -> dict[str, Any]:
    """Every drawn quantity of case ``index`` by column name (depends on (seed, index) only)."""
    seed = campaign.seed if seed is None else seed
    values: dict[str, Any] = {}
    grid = [v for v in campaign.vary if v.dist == "grid"]
    rest = index % campaign.grid_size
    point: dict[str, Any] = {}
    for v in reversed(grid):  # the last grid quantity varies fastest
        point[v.name] = v.args[rest % len(v.args)]
        rest //= len(v.args)
    # coefficient_factor first, so a factor.<coefficient> of its own replaces it
    order = sorted(campaign.vary, key=lambda v: v.name != "coefficient_factor")
    for v in order:
        if v.name == "coefficient_factor":
            for f in HYDRO_FIELDS:
                values[f"factor.{f}"] = _sample(v, _rng(seed, index, f"factor.{f}"))
        elif v.dist == "grid":
            values[v.name] = point[v.name]
        else:
            values[v.name] = _sample(v, _rng(seed, index, v.name))
    if "noise_seed" not in values:
        values["noise_seed"] = int(_rng(seed, index, "noise_seed").integers(0, 2**31 - 1))
    return {k: values[k] for k in campaign.drawn_names}


@dataclass(frozen=True)
class CaseSetup:
    """A drawn case made concrete: the plant, the shifted scenario and its spec."""

    index: int
    values: Mapping[str, Any]
    plant: PlantConfig
    sensors: SensorConfig
    scenario: Scenario
    plant_spec: PlantSpec
    control: ControlConfig
    tick_hz: float
    noise_seed: int


def _with_step_event(
    scenario: Scenario, kind: str, changes: Mapping[str, float], defaults: Mapping[str, float]
) -> Scenario:
    """Events of ``kind`` at or before the step get ``changes``; one is added at 0 if none."""
    t_step = min(e.time_s for e in scenario.events if e.kind == "depth_target")
    events, found = [], False
    for e in scenario.events:
        if e.kind == kind and e.time_s <= t_step + 1e-9:
            e = dataclasses.replace(e, params={**e.params, **changes})
            found = True
        events.append(e)
    if not found:
        events.append(Event(time_s=0.0, kind=kind, params={**defaults, **changes}))
    return dataclasses.replace(scenario, events=tuple(sorted(events, key=lambda e: e.time_s)))


def setup(campaign: Campaign, index: int, values: Mapping[str, Any]) -> CaseSetup:
    """The plant, scenario (events shifted by the fair spec) and control config of a draw."""
    plant = campaign.vehicle.plant
    changes: dict[str, Any] = {
        f: getattr(plant, f) * values[f"factor.{f}"]
        for f in HYDRO_FIELDS
        if f"factor.{f}" in values
    }
    if "fin_limit_rad" in values:
        changes["fin_limit_rad"] = values["fin_limit_rad"]
    plant = dataclasses.replace(plant, **changes)
    scenario = campaign.scenario
    if "net_buoyancy_n" in values:
        scenario = _with_step_event(
            scenario, "buoyancy", {"net_buoyancy_n": values["net_buoyancy_n"]}, {}
        )
    current = {
        key: values[name]
        for name, key in (
            ("current_vertical_mps", "vertical_mps"),
            ("current_horizontal_mps", "horizontal_mps"),
        )
        if name in values
    }
    if current:
        scenario = _with_step_event(
            scenario, "current", current, {"vertical_mps": 0.0, "horizontal_mps": 0.0}
        )
    if "speed_mps" in values:
        initial = dataclasses.replace(scenario.initial, speed_mps=values["speed_mps"])
        scenario = dataclasses.replace(scenario, initial=initial)
    control = campaign.control
    for name, value in values.items():
        if name.startswith("control."):
            control = replace_path(control, name[len("control.") :], value, campaign.source)
    scenario, plant_spec = fair_case(scenario, plant, control.governor.theta_max_rad, campaign.spec)
    return CaseSetup(
        index=index,
        values=dict(values),
        plant=plant,
        sensors=campaign.vehicle.sensors,
        scenario=scenario,
        plant_spec=plant_spec,
        control=control,
        tick_hz=float(values.get("tick_hz", campaign.tick_hz)),
        noise_seed=int(values["noise_seed"]),
    )


def fly_inprocess(
    campaign: Campaign,
    case: CaseSetup,
    ctl: Controller,
    observe: Callable[[Simulation], None] | None = None,
) -> Metrics:
    """``ctl`` on the case through the in-process loop (auv_lab.closed_loop): its metrics
    under the campaign's spec windows (``observe``: the loop's hook, for an oracle)."""
    res = run_closed_loop(
        ctl,
        case.plant,
        case.sensors,
        case.scenario,
        case.noise_seed,
        case.tick_hz,
        observe=observe,
    )
    return campaign.spec.metrics(res.columns, res.event_times_s)


def run_inprocess(campaign: Campaign, case: CaseSetup, controller: str) -> tuple[Metrics, bool]:
    """One controller on the case through the in-process loop: its metrics, and whether
    its stern-plane authority monitor declared ``lost`` (a healthy plant: a false alarm; a
    controller without a monitor never does)."""
    ctl = make_controller(case.control, controller)
    metrics = fly_inprocess(campaign, case, ctl)
    monitor = getattr(ctl, "authority", None)
    lost = monitor is not None and monitor.status().health == "lost"
    return metrics, lost


def scenario_mapping(scenario: Scenario) -> dict[str, Any]:
    """A scenario as the YAML mapping ``sitl.scenario.load_scenario`` reads back."""
    initial = {k: v for k, v in plain(scenario.initial).items() if v is not None}
    return {
        "name": scenario.name,
        "description": scenario.description,
        "duration_s": scenario.duration_s,
        "noise": scenario.noise,
        "initial": initial,
        "events": [{"time_s": e.time_s, "kind": e.kind, **e.params} for e in scenario.events],
    }


def run_mavlink(campaign: Campaign, case: CaseSetup, controller: str) -> tuple[Metrics, bool]:
    """One controller on the case as the real two processes (auv-sitl --lockstep and
    ``autopilot run --clock vehicle``) on free loopback ports, via auv_lab.experiment.

    The case's files go to a temporary directory on the worker, removed on success and
    kept (named in the error) on failure.
    """
    from auv_lab.experiment import load_run, run_one

    tmp = Path(tempfile.mkdtemp(prefix=f"auv-case{case.index}-{controller}-"))
    vehicle = dict(campaign.vehicle_raw)
    vehicle["plant"] = plain(case.plant)
    vehicle["sensors"] = plain(case.sensors)
    vehicle["mavlink"] = {**(vehicle.get("mavlink") or {}), "frame_hz": case.tick_hz}
    dump_yaml(vehicle, tmp / "vehicle.yaml")
    dump_yaml(scenario_mapping(case.scenario), tmp / "scenario.yaml")
    service = yaml.safe_load(campaign.service_config_path.read_text(encoding="utf-8")) or {}
    service["tick_hz"] = case.tick_hz
    telemetry = service.setdefault("telemetry", {})
    telemetry["speed_mps"] = case.plant_spec.speed_mps
    # The depth reference pinned to the simulated vehicle's own (what the service would read
    # from BARO2_GND_PRESS / BARO_SPEC_GRAV): a campaign judges control, and the read-back at
    # start takes a wall-clock-dependent number of lockstep frames, which would make a
    # MAVLink case start later than the same case in process by a varying fraction of a second.
    for key in ("surface_pa", "spec_grav"):
        if telemetry.get(key) is None:  # null in the shipped config: take it from the FC
            telemetry[key] = getattr(case.sensors, key)
    service["control"] = plain(case.control)
    dump_yaml(service, tmp / "service.yaml")
    paths = run_one(
        controller,
        tmp / "scenario.yaml",
        case.scenario,
        tmp,
        service_config=tmp / "service.yaml",
        vehicle_config=tmp / "vehicle.yaml",
        realtime=False,
        seed=case.noise_seed,
        progress=False,
    )
    run = load_run(paths)
    metrics = campaign.spec.metrics(run.record, disturbance_times_s(case.scenario))
    health = run.record.get("authority_health")  # 0 ok, 1 degraded, 2 lost (flight record)
    lost = health is not None and bool(np.nanmax(health, initial=0.0) >= 2.0)
    shutil.rmtree(tmp, ignore_errors=True)
    return metrics, lost


def columns(campaign: Campaign) -> list[str]:
    """results.csv header: one row per case x controller."""
    return [
        "case",
        "controller",
        "seed",
        *campaign.drawn_names,
        "settling_bound_s",
        "settling_limit_s",
        "event_time_s",
        "attainable_settling_s",
        "attainable",
        "heave_coupling_ratio",
        *METRIC_NAMES,
        "settling_ratio",
        *(f"pass_{c}" for c in CRITERIA),
        "passed",
        "authority_lost",
        "worker",
        "wall_s",
        "error",
    ]


def worker_address() -> str:
    """The Dask worker running this task ("local" outside a worker)."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".replace("\n", " | ")


def run_case(campaign: Campaign, index: int, mode: str = "inprocess") -> list[dict[str, Any]]:
    """Rows (one per controller) of case ``index``; errors become rows, never exceptions."""
    worker = worker_address()
    values = draw(campaign, index)
    base: dict[str, Any] = {"case": index, "seed": campaign.seed, **values, "worker": worker}
    t0 = time.perf_counter()
    try:
        case = setup(campaign, index, values)
    except Exception as exc:  # a plant or scenario that cannot be built: every row says why
        wall = time.perf_counter() - t0
        return [
            {**base, "controller": c, "passed": False, "wall_s": wall, "error": _error(exc)}
            for c in campaign.controllers
        ]
    ps = case.plant_spec
    # the plant's own best pitch-limited way in (auv_lab.spec): a settling limit below it
    # is the spec's, not the controller's, failure
    best = pitch_limited_settling_s(
        case.scenario, case.plant, case.control.governor.theta_max_rad, campaign.spec
    )
    coupling = heave_coupling_ratio(case.plant, ps.speed_mps)
    run = run_inprocess if mode == "inprocess" else run_mavlink
    rows = []
    for controller in campaign.controllers:
        t0 = time.perf_counter()
        row: dict[str, Any] = {
            **base,
            "controller": controller,
            "settling_bound_s": ps.settling_bound_s,
            "settling_limit_s": ps.settling_limit_s,
            "event_time_s": ps.event_time_s,
            "attainable_settling_s": best,
            "attainable": best <= ps.settling_limit_s,
            "heave_coupling_ratio": coupling,
        }
        try:
            m, row["authority_lost"] = run(campaign, case, controller)
            verdict = ps.judge(m)
            row.update(m.as_dict())
            row["settling_ratio"] = m.settling_time_s / ps.settling_bound_s
            row.update({f"pass_{k}": ok for k, ok in verdict.items()})
            row["passed"] = all(verdict.values())
            row["error"] = ""
        except Exception as exc:  # one controller's failure is its row, the others still run
            row["passed"] = False
            row["error"] = _error(exc)
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows
