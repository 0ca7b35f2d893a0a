"""Campaign files: which scenario, which controllers, what varies and how, and the spec.

A campaign file is YAML (paths relative to the file): ``name``, ``scenario``, ``vehicle``,
``service_config`` (its ``control:`` section is the base control config), ``controllers``,
``cases``, ``seed``, ``tick_hz``, fixed ``control`` changes by dotted key, ``vary`` and
``spec`` (:class:`auv_lab.spec.Spec` fields); docs/campaigns.md "Campaign files" has the
shipped example. A varied quantity is a constant, or one of ``{uniform: [lo, hi]}``,
``{normal: [mean, std]}`` (clipped to the quantity's declared bounds), ``{choice: [...]}``
(drawn) or ``{grid: [...]}`` (swept: the grid quantities form a Cartesian product, case
``i`` takes point ``i mod size``, and ``cases`` defaults to the product's size). The
quantities (:data:`QUANTITIES`) and ``control.<key>`` are checked against their own
declarations (bounds, type, choices); a ``_rad`` quantity may be written ``_deg``. Every
problem of the file is reported at once, each naming the file, the key and the bound.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from autopilot.config import ServiceConfig
from autopilot.config import load as load_service_config
from autopilot.control.config import CONTROLLERS, ControlConfig
from auv_common.settings import (
    ConfigError,
    ParamInfo,
    Problem,
    build,
    iter_params,
    param,
    read_yaml,
    replace_path,
    section,
)
from auv_common.shipped import shipped
from auv_lab.closed_loop import HYDRO_FIELDS
from auv_lab.spec import Spec
from sitl.scenario import Buoyancy, Current, InitialConditions, Scenario, load_scenario
from sitl.vehicle_config import PlantConfig, VehicleConfig, vehicle_from_mapping

DISTRIBUTIONS = ("uniform", "normal", "choice", "grid")
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class LabQuantities:
    """Quantities declared by the campaign itself (the others belong to the plant/scenario)."""

    coefficient_factor: float = param(
        1.0, lo=0.01, hi=10.0, unit="1", doc="factor on one hydrodynamic coefficient"
    )
    noise_seed: int = param(0, lo=0, hi=2**31 - 1, doc="sensor noise seed of the SITL")


#: Varied quantity -> (the settings object that declares it, its key there).
QUANTITIES: dict[str, tuple[Any, str]] = {
    "coefficient_factor": (LabQuantities(), "coefficient_factor"),
    **{f"factor.{f}": (LabQuantities(), "coefficient_factor") for f in HYDRO_FIELDS},
    "net_buoyancy_n": (Buoyancy(), "net_buoyancy_n"),
    "speed_mps": (InitialConditions(), "speed_mps"),
    "current_vertical_mps": (Current(), "vertical_mps"),
    "current_horizontal_mps": (Current(), "horizontal_mps"),
    "noise_seed": (LabQuantities(), "noise_seed"),
    "fin_limit_rad": (PlantConfig(), "fin_limit_rad"),
    "tick_hz": (ServiceConfig(), "tick_hz"),
}


@dataclass(frozen=True)
class Head:
    """The campaign file's scalar keys (``vary`` and ``control`` are checked separately)."""

    name: str = param("", doc="short name for the results and the report")
    description: str = param("", doc="what the campaign shows")
    scenario: str = param("", doc="scenario file, relative to this file (required)")
    vehicle: str = param("", doc="SITL vehicle file (default: config/vehicles/remus100.yaml)")
    service_config: str = param(
        "", doc="service config, its control: section the base (default: config/autopilot.yaml)"
    )
    controllers: tuple[str, ...] = param(
        ("asmc", "smc", "pid"), choices=CONTROLLERS, doc="controllers run on every case"
    )
    cases: int | None = param(None, lo=1, hi=10_000_000, doc="cases (default: the grid size)")
    seed: int = param(1, lo=0, hi=2**63 - 1, doc="case i's draw depends only on (seed, i)")
    tick_hz: float = param(20.0, lo=1.0, hi=200.0, unit="Hz", doc="control tick rate")
    spec: Spec = section(Spec, "the fair per-plant spec (auv_lab.spec)")


@dataclass(frozen=True)
class Varied:
    """One varied quantity: its column name, distribution and arguments (stored units)."""

    name: str
    dist: str  # constant | uniform | normal | choice | grid
    args: tuple[Any, ...]
    lo: float | None = None  # declared bounds (normal draws are clipped to them)
    hi: float | None = None
    integer: bool = False


@dataclass(frozen=True)
class Campaign:
    """A checked campaign: everything a worker needs to build and run any case (picklable)."""

    name: str
    description: str
    source: str
    scenario_path: Path
    scenario: Scenario
    vehicle_path: Path
    vehicle: VehicleConfig
    vehicle_raw: Mapping[str, Any]
    service_config_path: Path
    control: ControlConfig
    controllers: tuple[str, ...]
    cases: int
    seed: int
    tick_hz: float
    vary: tuple[Varied, ...]
    spec: Spec

    @property
    def grid_size(self) -> int:
        """Points in the Cartesian product of the grid quantities (1 if none)."""
        return math.prod(len(v.args) for v in self.vary if v.dist == "grid")

    @property
    def drawn_names(self) -> tuple[str, ...]:
        """Column names of every drawn quantity of a case, in a fixed order."""
        names: list[str] = []
        for v in self.vary:
            if v.name == "coefficient_factor":
                names.extend(f"factor.{f}" for f in HYDRO_FIELDS)
            else:
                names.append(v.name)
        if "noise_seed" not in names:
            names.append("noise_seed")
        return tuple(dict.fromkeys(names))


def _info(obj: Any, key: str) -> ParamInfo:
    return next(p for p in iter_params(type(obj)) if p.key == key)


def _target(name: str, control: ControlConfig) -> tuple[Any, str, str, float] | None:
    """(settings object, key, stored name, unit factor) for a written quantity name."""
    stored, factor = name, 1.0
    for rad, deg in (("_rad", "_deg"), ("_radps", "_degps")):
        if name.endswith(deg):
            stored, factor = name[: -len(deg)] + rad, _DEG
    if stored in QUANTITIES:
        obj, key = QUANTITIES[stored]
        return obj, key, stored, factor
    if stored.startswith("control."):
        key = stored[len("control.") :]
        if any(p.key == key for p in iter_params(ControlConfig)):
            return control, key, stored, factor
    return None


def _check_value(
    obj: Any, key: str, value: Any, where: str, source: str, factor: float = 1.0
) -> list[Problem]:
    """Problems of ``value`` (stored unit) for ``key`` of ``obj``; bounds in the written unit."""
    if factor != 1.0 and isinstance(value, float):
        info = _info(obj, key)
        written = f"{value / factor:g}"
        if info.lo is not None and value < info.lo:
            return [Problem(source, where, f"{written} is below the minimum {info.lo / factor:g}")]
        if info.hi is not None and value > info.hi:
            return [Problem(source, where, f"{written} is above the maximum {info.hi / factor:g}")]
    try:
        replace_path(obj, key, value, source)
    except ConfigError as exc:
        return [Problem(source, where, p.message) for p in exc.problems]
    return []


def _scaled(value: Any, factor: float) -> Any:
    if factor == 1.0 or isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    return float(value) * factor


def _varied(
    name: str, raw: Any, control: ControlConfig, source: str
) -> tuple[Varied | None, list[Problem]]:
    where = f"vary.{name}"
    target = _target(name, control)
    if target is None:
        known = ", ".join(k for k in QUANTITIES if not k.startswith("factor."))
        msg = f"unknown quantity (one of {known}, factor.<coefficient>, control.<key>)"
        return None, [Problem(source, where, msg)]
    obj, key, stored, factor = target
    info = _info(obj, key)
    integer = info.kind is int
    if not isinstance(raw, Mapping):
        value = _scaled(raw, factor)
        return Varied(stored, "constant", (value,)), _check_value(
            obj, key, value, where, source, factor
        )
    if len(raw) != 1 or next(iter(raw)) not in DISTRIBUTIONS:
        msg = f"expected a value or one of {{{'|'.join(DISTRIBUTIONS)}: [...]}}, got {dict(raw)!r}"
        return None, [Problem(source, where, msg)]
    dist, args = next(iter(raw.items()))
    where = f"{where}.{dist}"
    if not isinstance(args, list) or not args:
        return None, [Problem(source, where, f"expected a non-empty list, got {args!r}")]
    problems: list[Problem] = []
    if dist in ("uniform", "normal"):
        if info.kind not in (int, float) or (dist == "normal" and integer):
            kind = "real" if dist == "normal" else "numeric"
            return None, [Problem(source, where, f"{dist} is for {kind} quantities")]
        if len(args) != 2 or not all(
            isinstance(a, (int, float)) and not isinstance(a, bool) for a in args
        ):
            return None, [Problem(source, where, f"expected [two numbers], got {args!r}")]
        a, b = (_scaled(x, factor) for x in args)
        if dist == "uniform":
            problems += _check_value(obj, key, a, f"{where}[0]", source, factor)
            problems += _check_value(obj, key, b, f"{where}[1]", source, factor)
            if a > b:
                problems.append(Problem(source, where, f"lower end {args[0]} above {args[1]}"))
        else:
            problems += _check_value(obj, key, a, f"{where}[0]", source, factor)
            if b < 0:
                problems.append(Problem(source, f"{where}[1]", f"std {args[1]} below 0"))
        out = (a, b)
    else:
        out = tuple(_scaled(x, factor) for x in args)
        for i, x in enumerate(out):
            problems += _check_value(obj, key, x, f"{where}[{i}]", source, factor)
    return Varied(stored, dist, out, info.lo, info.hi, integer), problems


def _path(base: Path, raw: str) -> Path:
    p = Path(raw)
    return p if p.is_absolute() else (base / p)


def _loaded(fn: Any, path: Path, key: str, source: str) -> tuple[Any, list[Problem]]:
    try:
        return fn(path), []
    except ConfigError as exc:
        problems = exc.problems
        if len(problems) == 1 and problems[0].key == "<file>":
            return None, [Problem(source, key, f"{path}: {problems[0].message}")]
        return None, problems


def campaign_from_mapping(data: Any, source: str, base_dir: Path) -> Campaign:
    """Check a parsed campaign file; one ConfigError lists every problem found."""
    if not isinstance(data, Mapping):
        raise ConfigError([Problem(source, "<top>", "expected a mapping")])
    problems: list[Problem] = []
    head: Head | None = None
    try:
        head = build(Head, {k: v for k, v in data.items() if k not in ("vary", "control")}, source)
    except ConfigError as exc:
        problems += exc.problems
    h = head or Head()
    paths = {}  # a head with problems still names its files, so theirs are reported too
    for key, default in (
        ("scenario", ""),
        ("vehicle", str(shipped("vehicles/remus100.yaml"))),
        ("service_config", str(shipped("autopilot.yaml"))),
    ):
        raw = getattr(h, key) if head is not None else data.get(key)
        paths[key] = _path(base_dir, raw) if isinstance(raw, str) and raw else None
        if paths[key] is None and default:
            paths[key] = Path(default)
    if paths["scenario"] is None and (head is not None or "scenario" not in data):
        problems.append(Problem(source, "scenario", "a value is required (a scenario file)"))

    service, errs = _loaded(load_service_config, paths["service_config"], "service_config", source)
    problems += errs
    control = service.control if service is not None else ControlConfig()
    raw_control = data.get("control") or {}
    if not isinstance(raw_control, Mapping):
        problems.append(Problem(source, "control", "expected a mapping of dotted keys"))
        raw_control = {}
    for key, value in raw_control.items():
        target = _target(f"control.{key}", control)
        if target is None:
            problems.append(Problem(source, f"control.{key}", "unknown control key"))
            continue
        _, ckey, _, factor = target
        try:
            control = replace_path(control, ckey, _scaled(value, factor), source)
        except ConfigError as exc:
            problems += [Problem(source, f"control.{key}", p.message) for p in exc.problems]

    raw_vary = data.get("vary") or {}
    vary: list[Varied] = []
    if not isinstance(raw_vary, Mapping):
        problems.append(Problem(source, "vary", "expected a mapping of quantity: distribution"))
        raw_vary = {}
    for name, raw in raw_vary.items():
        v, errs = _varied(str(name), raw, control, source)
        problems += errs
        if v is not None:
            if any(o.name == v.name for o in vary):
                problems.append(Problem(source, f"vary.{name}", f"given twice (as {v.name})"))
            vary.append(v)

    scenario_path = paths["scenario"]
    scenario = None
    if scenario_path is not None:
        scenario, errs = _loaded(load_scenario, scenario_path, "scenario", source)
        problems += errs
    vehicle_path = paths["vehicle"]
    vehicle_raw, errs = _loaded(read_yaml, vehicle_path, "vehicle", source)
    problems += errs
    vehicle = None
    if vehicle_raw is not None:
        try:
            vehicle = vehicle_from_mapping(vehicle_raw, str(vehicle_path), ("mavlink",))
        except ConfigError as exc:
            problems += exc.problems
    if scenario is not None and not any(e.kind == "depth_target" for e in scenario.events):
        problems.append(Problem(source, "scenario", "the scenario has no depth_target step"))
    grid = math.prod(len(v.args) for v in vary if v.dist == "grid")
    if head is not None and head.cases is None and not any(v.dist == "grid" for v in vary):
        problems.append(Problem(source, "cases", "a value is required (no grid quantity)"))
    if problems or head is None or scenario is None or vehicle is None or scenario_path is None:
        raise ConfigError(problems)
    return Campaign(
        name=h.name or Path(source).stem,
        description=h.description,
        source=source,
        scenario_path=scenario_path,
        scenario=scenario,
        vehicle_path=vehicle_path,
        vehicle=vehicle,
        vehicle_raw=vehicle_raw,
        service_config_path=paths["service_config"],
        control=control,
        controllers=h.controllers,
        cases=h.cases if h.cases is not None else grid,
        seed=h.seed,
        tick_hz=h.tick_hz,
        vary=tuple(vary),
        spec=h.spec,
    )


def load_campaign(path: str | Path) -> Campaign:
    """Load and check a campaign file (paths in it are relative to the file)."""
    path = Path(path)
    return campaign_from_mapping(read_yaml(path), str(path), path.resolve().parent)


def with_overrides(campaign: Campaign, *, cases: int | None, seed: int | None) -> Campaign:
    """The campaign with the command line's ``--cases`` / ``--seed`` applied."""
    changes: dict[str, Any] = {}
    if cases is not None:
        changes["cases"] = cases
    if seed is not None:
        changes["seed"] = seed
    return dataclasses.replace(campaign, **changes)


def plain(obj: Any) -> Any:
    """A settings object (or anything in it) as plain YAML/JSON data: tuples become lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dump_yaml(data: Any, path: Path) -> Path:
    """Write plain data as YAML (block style, keys in order)."""
    path.write_text(yaml.safe_dump(plain(data), sort_keys=False), encoding="utf-8")
    return path
