"""Scenario files: duration, initial conditions and timed events, loaded into frozen objects.

A scenario is YAML (``name``, ``duration_s``, ``noise``, ``initial: {depth_m, pitch_deg,
speed_mps}``, ``events: [{time_s, kind, ...}]``). Every event is checked against the
declaration of its kind (:data:`EVENT_KINDS`) with the same rules as every other config
file (:mod:`auv_common.settings`): unknown keys, wrong types and out-of-range values are
all reported at once, each naming the file, the key (``events[2].depth_m``) and the bound;
an event later than ``duration_s`` is an error too. Writing one: docs/sitl-model.md
section 5.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auv_common.settings import ConfigError, Problem, build, param, read_yaml, section
from sitl.sensors import SENSOR_CHOICES

_DEG = math.pi / 180.0
MAX_TIME_S = 7 * 24 * 3600.0
FLOAT32_MAX = 3.4028234663852886e38  # PARAM_VALUE.param_value is a float32


@dataclass(frozen=True)
class Event:
    """One timed scenario event: ``params`` holds the kind's declared fields (units in names)."""

    time_s: float
    kind: str
    params: Mapping[str, Any]


# --- per-kind declarations (time_s is common to all) -------------------------------------


def _time() -> Any:
    return param(0.0, lo=0.0, hi=MAX_TIME_S, unit="s", doc="when the event fires")


@dataclass(frozen=True)
class DepthTarget:
    """A ground station sends a new depth target (the endpoint forwards it to the service)."""

    time_s: float = _time()
    depth_m: float = param(0.0, lo=0.0, hi=6000.0, unit="m", doc="target depth, down +")


@dataclass(frozen=True)
class ScaleCoefficients:
    """Every hydrodynamic coefficient becomes ``factor`` times its nominal value."""

    time_s: float = _time()
    factor: float = param(1.0, lo=0.1, hi=10.0, unit="1", doc="absolute, relative to nominal")
    added_mass: bool = param(True, doc="scale the added-mass coefficients too")


@dataclass(frozen=True)
class DisplaceDepth:
    """The vehicle is moved instantly in depth (the paper's sudden variation)."""

    time_s: float = _time()
    delta_m: float = param(0.0, lo=-100.0, hi=100.0, unit="m", doc="added to depth, down +")


@dataclass(frozen=True)
class SetSpeed:
    """The speed loop holds a new surge speed from now on (a step)."""

    time_s: float = _time()
    speed_mps: float = param(1.5, lo=0.0, hi=5.0, unit="m/s", doc="new surge speed")


@dataclass(frozen=True)
class Current:
    """A uniform constant current from now on (both components replaced)."""

    time_s: float = _time()
    vertical_mps: float = param(0.0, lo=-2.0, hi=2.0, unit="m/s", doc="earth frame, down +")
    horizontal_mps: float = param(0.0, lo=-3.0, hi=3.0, unit="m/s", doc="along track, + ahead")


@dataclass(frozen=True)
class Buoyancy:
    """The net buoyancy B - W changes (payload dropped, ballast, density change)."""

    time_s: float = _time()
    net_buoyancy_n: float = param(0.0, lo=-100.0, hi=100.0, unit="N", doc="B - W, + rises")


@dataclass(frozen=True)
class SensorWindow:
    """A sensor group drops out (reports nothing) or freezes (repeats) for a while."""

    time_s: float = _time()
    sensor: str = param("depth", choices=SENSOR_CHOICES, doc="depth | attitude | all")
    duration_s: float = param(1.0, lo=0.0, hi=MAX_TIME_S, unit="s", doc="window length")


@dataclass(frozen=True)
class SensorGlitch:
    """One sample of a sensor group is offset by ``magnitude`` (a spike)."""

    time_s: float = _time()
    sensor: str = param("depth", choices=SENSOR_CHOICES, doc="depth | attitude | all")
    magnitude: float = param(
        1.0, lo=-1000.0, hi=1000.0, unit="m or rad", doc="m for depth, rad (rad/s) for attitude"
    )


@dataclass(frozen=True)
class LinkLoss:
    """The MAVLink link is down: the SITL neither sends nor reads for a while."""

    time_s: float = _time()
    duration_s: float = param(1.0, lo=0.0, hi=MAX_TIME_S, unit="s", doc="outage length")


@dataclass(frozen=True)
class ReadStall:
    """The flight controller stops servicing what it receives for a while (a UART it no
    longer reads): every message that arrives waits, unhandled and unanswered, and is
    handled in order when the stall ends (the backlog read at once), while its telemetry
    keeps flowing. In lockstep an elevator command still ends a frame's wait (pacing only)."""

    time_s: float = _time()
    duration_s: float = param(5.0, lo=0.0, hi=MAX_TIME_S, unit="s", doc="stall length")


@dataclass(frozen=True)
class ServoFunction:
    """A ground station sets SERVOn_FUNCTION in flight (as a PARAM_SET would): given a
    function DO_SET_SERVO may not drive (a motor, 33), the output refuses every further
    DO_SET_SERVO with MAV_RESULT_FAILED and "Channel n is already in use", as ArduSub."""

    time_s: float = _time()
    servo: int = param(9, lo=1, hi=16, doc="output number (SERVOn)")
    function: int = param(33, lo=-1, hi=200, doc="SERVOn_FUNCTION value (33 = motor 1)")


def _fault_duration() -> Any:
    return param(None, lo=0.0, hi=MAX_TIME_S, unit="s", doc="fault length (absent: until the end)")


@dataclass(frozen=True)
class FinStuck:
    """The stern plane jams behind a healthy servo: it stays at ``angle_rad`` whatever is
    commanded, while the servo (SERVO_OUTPUT_RAW) still reports the command."""

    time_s: float = _time()
    angle_rad: float | None = param(
        None,
        lo=-45.0 * _DEG,
        hi=45.0 * _DEG,
        unit="rad",
        doc="angle the plane jams at, within the fin limit (absent: where it is now)",
    )
    duration_s: float | None = _fault_duration()


@dataclass(frozen=True)
class FinDisconnected:
    """The linkage is broken: the plane streamlines at trim (0 rad) and stays there, while
    the servo still reports the command."""

    time_s: float = _time()
    duration_s: float | None = _fault_duration()


@dataclass(frozen=True)
class FinGain:
    """The plane acts, but weaker or stronger (a damaged plane): its force and moment
    times ``factor``."""

    time_s: float = _time()
    factor: float = param(0.3, lo=0.0, hi=2.0, unit="1", doc="fin effectiveness factor")
    duration_s: float | None = _fault_duration()


@dataclass(frozen=True)
class FcParam:
    """The flight controller reports parameter ``name`` as ``value`` from now on (a lying or
    misconfigured flight controller; what it does is unchanged) and broadcasts it once as
    PARAM_VALUE, as ArduPilot does after a ground station's PARAM_SET."""

    time_s: float = _time()
    name: str = param("BARO_SPEC_GRAV", doc="parameter name (one of the simulated table's)")
    value: str = param(
        "1.0", doc="the value reported, as text so that nan, inf and -inf can be given too"
    )
    param_type: str = param(
        "own",
        choices=("own", "real32", "uint8", "int8", "uint16", "int16", "uint32", "int32"),
        doc="the MAV_PARAM_TYPE it is sent with (own: the parameter's real type)",
    )

    def __post_init__(self) -> None:
        try:
            v = float(self.value)
        except ValueError:
            raise ValueError(f"value {self.value!r} is not a number (nan and inf are)") from None
        if math.isfinite(v) and abs(v) > FLOAT32_MAX:
            raise ValueError(f"value {self.value} does not fit a float32 param_value")


@dataclass(frozen=True)
class SpeedReading:
    """The speed sensor lies: VFR_HUD reports ``values_mps`` in turn, one per message,
    instead of the surge speed (the physics is unchanged)."""

    time_s: float = _time()
    values_mps: tuple[float, ...] = param(
        (0.0,), lo=-1000.0, hi=1000.0, unit="m/s", doc="readings sent in turn, cycled"
    )
    duration_s: float | None = _fault_duration()


EVENT_KINDS: dict[str, type] = {
    "depth_target": DepthTarget,
    "scale_coefficients": ScaleCoefficients,
    "displace_depth": DisplaceDepth,
    "set_speed": SetSpeed,
    "current": Current,
    "buoyancy": Buoyancy,
    "sensor_dropout": SensorWindow,
    "sensor_freeze": SensorWindow,
    "sensor_glitch": SensorGlitch,
    "link_loss": LinkLoss,
    "read_stall": ReadStall,
    "servo_function": ServoFunction,
    "fin_stuck": FinStuck,
    "fin_disconnected": FinDisconnected,
    "fin_gain": FinGain,
    "fc_param": FcParam,
    "speed_reading": SpeedReading,
}


#: Kinds the MAVLink endpoint acts on (the simulation only passes them on).
ENDPOINT_KINDS = frozenset(("depth_target", "read_stall", "servo_function"))


@dataclass(frozen=True)
class InitialConditions:
    """Initial state; a null (absent) entry keeps the vehicle file's value."""

    depth_m: float | None = param(None, lo=-5.0, hi=6000.0, unit="m", doc="depth, down +")
    pitch_rad: float | None = param(
        None, lo=-80.0 * _DEG, hi=80.0 * _DEG, unit="rad", doc="pitch, nose-up +"
    )
    heave_mps: float | None = param(None, lo=-5.0, hi=5.0, unit="m/s", doc="heave w, down +")
    pitch_rate_radps: float | None = param(None, lo=-5.0, hi=5.0, unit="rad/s", doc="q")
    speed_mps: float | None = param(None, lo=0.0, hi=5.0, unit="m/s", doc="surge speed u0")
    fin_rad: float | None = param(
        None, lo=-45.0 * _DEG, hi=45.0 * _DEG, unit="rad", doc="stern plane and its command"
    )


#: What ``auv-experiment`` judges a scenario by (auv_lab.judge): ``steps`` each depth
#: change against the fair step spec, ``hold`` the depth held through sensor or link loss
#: (error band, failsafe entry and exit, recovery), ``authority`` the stern-plane monitor's
#: verdict on a fin fault and its detection time, ``none`` metrics only, ``auto`` one of
#: these chosen from the events (a fin fault: authority; a depth change: steps; else hold).
JUDGEMENTS: tuple[str, ...] = ("auto", "steps", "hold", "authority", "none")


@dataclass(frozen=True)
class Scenario:
    """A whole scenario. ``events`` are sorted by time (file order kept for equal times)."""

    name: str = param("", doc="short name for records and plots")
    description: str = param("", doc="what the scenario shows")
    judge: str = param("auto", choices=JUDGEMENTS, doc="what auv-experiment judges (auv_lab.judge)")
    duration_s: float = param(60.0, lo=0.05, hi=MAX_TIME_S, unit="s", doc="run length")
    noise: bool = param(True, doc="sensor noise on (biases always apply)")
    initial: InitialConditions = section(InitialConditions, "initial state")
    events: tuple[Event, ...] = dataclasses.field(default=(), metadata={"doc": "timed events"})


def _event(raw: Any, index: int, source: str) -> tuple[Event | None, list[Problem]]:
    key = f"events[{index}]"
    if not isinstance(raw, Mapping):
        return None, [Problem(source, key, f"expected a mapping, got {raw!r}")]
    kind = raw.get("kind")
    if kind is None:
        return None, [Problem(source, f"{key}.kind", "a value is required")]
    if kind not in EVENT_KINDS:
        msg = f"{kind!r} is not one of {', '.join(EVENT_KINDS)}"
        return None, [Problem(source, f"{key}.kind", msg)]
    if "time_s" not in raw:
        return None, [Problem(source, f"{key}.time_s", "a value is required")]
    body = {k: v for k, v in raw.items() if k != "kind"}
    try:
        obj = build(EVENT_KINDS[kind], body, source, prefix=f"{key}.")
    except ConfigError as exc:
        return None, exc.problems
    params = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name != "time_s"}
    return Event(time_s=obj.time_s, kind=kind, params=params), []


def scenario_from_mapping(data: Mapping[str, Any] | None, source: str) -> Scenario:
    """Build a :class:`Scenario` from parsed YAML, or raise one ConfigError listing every fault."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError([Problem(source, "<top>", "expected a mapping")])
    problems: list[Problem] = []
    head = {k: v for k, v in data.items() if k != "events"}
    scenario: Scenario | None = None
    try:
        scenario = build(Scenario, head, source)
    except ConfigError as exc:
        problems.extend(exc.problems)
    raw_events = data.get("events") or []
    events: list[Event] = []
    if not isinstance(raw_events, list):
        problems.append(Problem(source, "events", "expected a list of events"))
        raw_events = []
    for i, raw in enumerate(raw_events):
        ev, errs = _event(raw, i, source)
        problems.extend(errs)
        if ev is None:
            continue
        if scenario is not None and ev.time_s > scenario.duration_s:
            msg = f"{ev.time_s:g} is above the maximum {scenario.duration_s:g} (duration_s)"
            problems.append(Problem(source, f"events[{i}].time_s", msg))
        events.append(ev)
    if problems or scenario is None:
        raise ConfigError(problems)
    events.sort(key=lambda e: e.time_s)  # stable: file order for equal times
    return dataclasses.replace(scenario, events=tuple(events))


def disturbance_times_s(scenario: Scenario) -> tuple[float, ...]:
    """Times of the events other than depth targets: where the metrics' windows end."""
    return tuple(sorted({e.time_s for e in scenario.events if e.kind != "depth_target"}))


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario YAML file (errors name the file, the key and the bound)."""
    return scenario_from_mapping(read_yaml(path), str(path))
