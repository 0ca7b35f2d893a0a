"""What ``auv-experiment`` judges a run by: the judgement its scenario declares.

A scenario's ``judge:`` field (:data:`sitl.scenario.JUDGEMENTS`) says what the scenario is
for, and :func:`plan` turns it into one or more *sections*, each with its own metrics and
criteria (a criterion passes when its metric is finite and at most its limit):

* ``steps``: each depth change (a ``depth_target`` that moves the target) is a section,
  judged with the fair step spec of :mod:`auv_lab.spec` at the conditions *that step* sees:
  the settling bound ``T`` is the time to cover ``|dz|`` at ``u(t) sin(theta_max) + w_c(t)``
  with the surge speed and the vertical current following the scenario's ``set_speed`` and
  ``current`` events (:func:`pitch_limited_bound_s`; one speed and one current give the
  spec's ``dz / (u sin(theta_max) + w_c)``). The step's window runs to the next step, or to
  the first *upset* before it (any event that is not a depth target, a speed, a current or
  a buoyancy: a displacement, new coefficients, a sensor or link fault); with an upset the
  window after it is judged for recovery and final steady RMS, exactly the paper's spec.
* ``hold``: the depth held at its target: the largest error and its RMS outside each
  upset's allowance (from the upset to ``recovery_max_s`` after its end), and per sensor
  dropout the failsafe's entry (at most the service's ``stale_s`` plus two ticks after the
  data stop), its exit (at most ``resume_ticks`` plus two ticks after they return) and the
  recovery back within ``recovery_band_m`` for good (at most ``recovery_max_s``).
* ``authority``: the stern-plane monitor on a fin fault: no alarm before the fault, and
  the expected verdict (``lost`` for a stuck or disconnected plane, ``degraded`` or worse
  for a weak one) within :attr:`Limits.detection_max_s` of it. A controller without a
  monitor (the PID baseline) is not judged.
* ``none``: the metrics of :mod:`auv_lab.metrics`, no criteria.

Times are the vehicle's: ``auv_lab.experiment.load_run`` puts a real-time record on the
SITL's clock, so events and windows line up whatever the two processes' start times.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_common.settings import param
from auv_lab.metrics import compute_metrics
from auv_lab.spec import Spec, pitch_limited_settling_s
from sitl.scenario import JUDGEMENTS, Event, Scenario
from sitl.vehicle_config import PlantConfig

FIN_FAULTS = frozenset({"fin_stuck", "fin_disconnected", "fin_gain"})
#: Events that set the conditions a step is flown in (in its bound), not upsets.
CONDITIONS = frozenset({"depth_target", "set_speed", "current", "buoyancy"})
#: Upsets the service must answer with its failsafe (sensor data stop arriving).
FAILSAFE_UPSETS = frozenset({"sensor_dropout"})
HEALTH_WORDS = ("ok", "degraded", "lost")

Record = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class Limits:
    """The limits the step spec (:class:`auv_lab.spec.Spec`) does not already hold."""

    detection_max_s: float = param(
        3.0,
        lo=0.0,
        hi=600.0,
        unit="s",
        doc="fin fault to the monitor's verdict (docs/control.md section 11: within 3 s)",
    )
    failsafe_margin_ticks: int = param(
        2, lo=0, hi=100, unit="1", doc="ticks allowed beyond stale_s / resume_ticks"
    )


@dataclass(frozen=True)
class ServiceTimes:
    """What the service's config says about its failsafe (``failsafe.*``, ``tick_hz``)."""

    stale_s: float = 0.5
    resume_ticks: int = 2
    tick_period_s: float = 0.05


@dataclass(frozen=True)
class Criterion:
    """One pass/fail: ``metric <= limit`` (NaN, never reached, fails)."""

    name: str
    metric: str
    limit: float
    unit: str

    def passed(self, metrics: Mapping[str, Any]) -> bool:
        value = metrics.get(self.metric)
        return isinstance(value, float) and math.isfinite(value) and value <= self.limit + 1e-12

    def words(self) -> str:
        return f"<= {self.limit:.3g} {self.unit}"


@dataclass(frozen=True)
class Band:
    """A tolerance band for the depth plot: ``lo_m..hi_m`` over ``start_s..end_s``."""

    start_s: float
    end_s: float
    lo_m: float
    hi_m: float
    label: str


@dataclass(frozen=True)
class Deadline:
    """A time limit for the plots: by ``time_s`` (absolute) ``label`` must have happened."""

    time_s: float
    label: str  # "settling limit", "recovery limit", "detection limit (3 s)"
    panel: str = "depth"  # the plot it belongs on: depth | authority


@dataclass(frozen=True)
class Section:
    """One judged part of a run: its title, criteria and how its metrics are measured."""

    title: str
    detail: str  # the limits' reasoning with this section's figures
    criteria: tuple[Criterion, ...]
    measure: Callable[[Record], dict[str, Any]] = field(compare=False, repr=False)
    bands: tuple[Band, ...] = ()  # shaded on the depth plot
    deadlines: tuple[Deadline, ...] = ()  # dashed verticals on the depth or authority plot


@dataclass(frozen=True)
class Plan:
    """A scenario's judgement: its kind, in words, and its sections."""

    kind: str
    words: str
    sections: tuple[Section, ...]


@dataclass(frozen=True)
class Verdict:
    """One run judged: per section its metrics and each criterion's pass (None: not judged)."""

    metrics: tuple[dict[str, Any], ...]
    passes: tuple[dict[str, bool] | None, ...]

    @property
    def meets(self) -> bool | None:
        """All criteria of the judged sections pass (None if no section was judged)."""
        judged = [p for p in self.passes if p is not None]
        return all(all(p.values()) for p in judged) if judged else None


def resolve(scenario: Scenario) -> str:
    """The judgement that applies: the scenario's ``judge``, ``auto`` chosen from the events."""
    kind = scenario.judge
    if kind not in JUDGEMENTS:
        raise ValueError(f"judge {kind!r} is not one of {', '.join(JUDGEMENTS)}")
    if kind != "auto":
        return kind
    if any(e.kind in FIN_FAULTS for e in scenario.events):
        return "authority"
    return "steps" if depth_steps(scenario) else "hold"


# --- steps -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Step:
    """One depth change of a scenario: when, from where, to where."""

    time_s: float
    from_m: float
    to_m: float


def depth_steps(scenario: Scenario, initial_depth_m: float = 0.0) -> list[Step]:
    """Every ``depth_target`` that moves the target (the first: from the initial depth)."""
    z = scenario.initial.depth_m
    z = initial_depth_m if z is None else z
    out = []
    for e in scenario.events:
        if e.kind == "depth_target" and abs(float(e.params["depth_m"]) - z) > 1e-9:
            out.append(Step(e.time_s, z, float(e.params["depth_m"])))
            z = float(e.params["depth_m"])
    return out


def _in_force(scenario: Scenario, kind: str, key: str, t_s: float, default: float) -> float:
    value = default
    for e in scenario.events:
        if e.kind == kind and e.time_s <= t_s + 1e-9:
            value = float(e.params[key])
    return value


def pitch_limited_bound_s(
    scenario: Scenario, step: Step, theta_max_rad: float, speed_mps: float
) -> float:
    """Time to cover ``|dz|`` from ``step.time_s`` at ``u(t) sin(theta_max) + w_c(t)``.

    ``u`` starts at ``speed_mps`` (the speed in force, or the plant's) and follows the
    scenario's ``set_speed`` events, the vertical current ``w_c`` (counted along the step)
    its ``current`` events; ``inf`` if the rate never covers the step.
    """
    sign = 1.0 if step.to_m >= step.from_m else -1.0
    t0 = step.time_s
    breaks = sorted(
        {e.time_s for e in scenario.events if e.kind in ("set_speed", "current") and e.time_s > t0}
    )
    left, t = abs(step.to_m - step.from_m), t0
    for nxt in [*breaks, math.inf]:
        u = _in_force(scenario, "set_speed", "speed_mps", t, speed_mps)
        w = _in_force(scenario, "current", "vertical_mps", t, 0.0) * sign
        rate = u * math.sin(theta_max_rad) + w
        if rate > 0.0 and left <= rate * (nxt - t):
            return t + left / rate - t0
        if rate > 0.0:
            left -= rate * (nxt - t)
        t = nxt
    return math.inf


def attainable_s(
    scenario: Scenario,
    step: Step,
    end_s: float,
    plant: PlantConfig,
    theta_max_rad: float,
    spec: Spec,
    speed_mps: float,
) -> float:
    """How soon this plant can settle ``step`` at all within the pitch limit (s, or inf).

    :func:`auv_lab.spec.pitch_limited_settling_s` flown from the step: the vehicle at rest
    at the step's start depth and the speed in force, the events before the step in force
    from the start and those up to ``end_s`` shifted with it. Not a criterion: it says
    whether a failed settling limit was within the plant's reach.
    """
    t0 = step.time_s
    before = [dataclasses.replace(e, time_s=0.0) for e in scenario.events
              if e.kind != "depth_target" and e.time_s <= t0 + 1e-9]  # fmt: skip
    after = [dataclasses.replace(e, time_s=e.time_s - t0) for e in scenario.events
             if e.kind != "depth_target" and t0 + 1e-9 < e.time_s < end_s]  # fmt: skip
    target = Event(time_s=0.0, kind="depth_target", params={"depth_m": step.to_m})
    initial = dataclasses.replace(
        scenario.initial,
        depth_m=step.from_m,
        pitch_rad=0.0,
        heave_mps=0.0,
        pitch_rate_radps=0.0,
        speed_mps=_in_force(scenario, "set_speed", "speed_mps", t0, speed_mps),
    )
    flown = dataclasses.replace(
        scenario,
        initial=initial,
        events=(target, *before, *after),
        duration_s=max(end_s - t0, 1.0),
    )
    return pitch_limited_settling_s(flown, plant, theta_max_rad, spec)


def _slice(rec: Record, t0: float, t1: float) -> dict[str, np.ndarray]:
    t = np.asarray(rec["t_s"], dtype=float)
    sel = (t >= t0) & (t < t1)
    return {k: np.asarray(v)[sel] for k, v in rec.items()}


def _step_section(
    index: int,
    step: Step,
    end_s: float,
    upset: Event | None,
    bound_s: float,
    spec: Spec,
    speeds: str,
    upset_words: str = "",
    attainable: float = math.nan,
) -> Section:
    limit = spec.settle_factor * bound_s
    crit = [
        Criterion("settling", "settling_time_s", limit, "s"),
        Criterion("overshoot", "overshoot_m", spec.overshoot_max_m, "m"),
    ]
    if upset is not None:
        crit += [
            Criterion("steady_before", "steady_rms_before_m", spec.steady_rms_max_m, "m"),
            Criterion("recovery", "recovery_time_s", spec.recovery_max_s, "s"),
        ]
    crit.append(Criterion("steady_final", "steady_rms_final_m", spec.steady_rms_max_m, "m"))
    events = (upset.time_s,) if upset is not None else ()

    def measure(rec: Record) -> dict[str, Any]:
        t = np.asarray(rec["t_s"], dtype=float)
        target = np.asarray(rec["target_depth_m"], dtype=float)
        # the step starts on the first tick that has the new target (one tick late at most)
        has = np.flatnonzero((t >= step.time_s - 1e-6) & (np.abs(target - step.to_m) < 1e-6))
        t_start = float(t[has[0]]) if has.size else math.inf
        m = compute_metrics(
            _slice(rec, t_start, end_s),
            events,
            settle_fraction=spec.settle_fraction,
            steady_window_s=spec.steady_window_s,
            recovery_band_m=spec.recovery_band_m,
        )
        return m.as_dict()

    dz = step.to_m - step.from_m
    band = spec.settle_fraction * abs(dz)
    window_end = upset.time_s if upset is not None else end_s
    bands = [
        Band(step.time_s, window_end, step.to_m - band, step.to_m + band,
             f"+-{spec.settle_fraction:.0%} of the step")
    ]  # fmt: skip
    deadlines = [Deadline(step.time_s + limit, "settling limit")] if math.isfinite(limit) else []
    if upset is not None:
        r = spec.recovery_band_m
        bands.append(Band(upset.time_s, end_s, step.to_m - r, step.to_m + r,
                          f"+-{r:g} m recovery band"))  # fmt: skip
        if upset.time_s + spec.recovery_max_s <= end_s:
            deadlines.append(Deadline(upset.time_s + spec.recovery_max_s, "recovery limit"))
    title = f"step {index}: {step.from_m:g} -> {step.to_m:g} m at {step.time_s:g} s"
    reach = f" (pitch-limited way in: {attainable:.3g} s)" if math.isfinite(attainable) else ""
    detail = f"{speeds} m/s: T = {bound_s:.3g} s, settling limit {limit:.3g} s{reach}" + (
        f", upset at {upset.time_s:g} s ({upset_words})" if upset is not None else ""
    )
    return Section(
        title=title,
        detail=detail,
        criteria=tuple(crit),
        measure=measure,
        bands=tuple(bands),
        deadlines=tuple(deadlines),
    )


def _speeds(scenario: Scenario, t0: float, t1: float, speed_mps: float) -> str:
    """The surge speeds a window sees, in words ("1.5 -> 1.0")."""
    seen = [_in_force(scenario, "set_speed", "speed_mps", t0, speed_mps)]
    seen += [
        float(e.params["speed_mps"])
        for e in scenario.events
        if e.kind == "set_speed" and t0 < e.time_s < t1
    ]
    return " -> ".join(f"{u:.1f}" for u in seen)


def _steps_plan(
    scenario: Scenario, plant: PlantConfig, theta_max_rad: float, spec: Spec
) -> tuple[str, list[Section]]:
    steps = depth_steps(scenario, plant.initial_depth_m)
    if not steps:
        raise ValueError(
            f"scenario {scenario.name!r} has no depth change: nothing to judge as steps"
        )
    speed0 = plant.speed_mps if scenario.initial.speed_mps is None else scenario.initial.speed_mps
    sections = []
    for i, step in enumerate(steps):
        end = steps[i + 1].time_s if i + 1 < len(steps) else scenario.duration_s
        upsets = [
            e for e in scenario.events
            if e.kind not in CONDITIONS and step.time_s + 1e-9 < e.time_s < end
        ]  # fmt: skip
        bound = pitch_limited_bound_s(scenario, step, theta_max_rad, speed0)
        t_seen = step.time_s + (bound if math.isfinite(bound) else end - step.time_s)
        speeds = _speeds(scenario, step.time_s, t_seen, speed0)
        first = upsets[0] if upsets else None
        kinds = ", ".join(e.kind for e in upsets if first and e.time_s == first.time_s)
        reach = attainable_s(scenario, step, end, plant, theta_max_rad, spec, speed0)
        sections.append(_step_section(i + 1, step, end, first, bound, spec, speeds, kinds, reach))
    words = (
        f"each depth change (a section per step) against the fair step spec: settle within "
        f"{spec.settle_fraction:.0%} of the step by {spec.settle_factor:g} x T, T the "
        f"pitch-limited time to cover the step at u(t) sin(theta_max = "
        f"{math.degrees(theta_max_rad):.3g} deg) + w_c(t) with the speeds and currents the "
        f"step sees; overshoot <= {spec.overshoot_max_m:g} m before the step's window ends "
        f"(the next step or the first upset); steady RMS <= {spec.steady_rms_max_m:g} m over "
        f"the last {spec.steady_window_s:g} s of each window; after an upset, back within "
        f"{spec.recovery_band_m:g} m for good within {spec.recovery_max_s:g} s"
    )
    return words, sections


# --- hold ------------------------------------------------------------------------------


def _upset_end_s(e: Event) -> float:
    d = e.params.get("duration_s")
    return e.time_s + (float(d) if isinstance(d, (int, float)) else 0.0)


def _hold_plan(
    scenario: Scenario, spec: Spec, limits: Limits, times: ServiceTimes
) -> tuple[str, list[Section]]:
    upsets = [e for e in scenario.events if e.kind not in CONDITIONS]
    margin_s = limits.failsafe_margin_ticks * times.tick_period_s
    entry_max = times.stale_s + margin_s
    exit_max = times.resume_ticks * times.tick_period_s + margin_s
    band = spec.recovery_band_m
    crit = [
        Criterion("hold_band", "hold_error_max_m", band, "m"),
        Criterion("hold_rms", "hold_rms_m", spec.steady_rms_max_m, "m"),
    ]
    for i, e in enumerate(upsets):
        sfx = "" if len(upsets) == 1 else f"_{i + 1}"
        if e.kind in FAILSAFE_UPSETS:
            crit += [
                Criterion(f"failsafe_entry{sfx}", f"failsafe_entry_s{sfx}", entry_max, "s"),
                Criterion(f"failsafe_exit{sfx}", f"failsafe_exit_s{sfx}", exit_max, "s"),
            ]
        crit.append(Criterion(f"recovery{sfx}", f"recovery_time_s{sfx}", spec.recovery_max_s, "s"))

    def measure(rec: Record) -> dict[str, Any]:
        t = np.asarray(rec["t_s"], dtype=float)
        err = np.asarray(rec["depth_m"], dtype=float) - np.asarray(rec["target_depth_m"], float)
        fs = np.asarray(rec.get("failsafe", np.zeros_like(t)), dtype=float) > 0.5
        allowed = np.zeros(t.shape, dtype=bool)
        for e in upsets:
            allowed |= (t >= e.time_s) & (t < _upset_end_s(e) + spec.recovery_max_s)
        held = np.isfinite(err) & ~allowed
        e_held = err[held]
        out: dict[str, Any] = {
            "hold_error_max_m": float(np.abs(e_held).max()) if e_held.size else math.nan,
            "hold_rms_m": float(np.sqrt(np.mean(e_held**2))) if e_held.size else math.nan,
        }
        for i, e in enumerate(upsets):
            sfx = "" if len(upsets) == 1 else f"_{i + 1}"
            t_end = _upset_end_s(e)
            if e.kind in FAILSAFE_UPSETS:
                entered = np.flatnonzero((t >= e.time_s) & fs)
                t_in = float(t[entered[0]]) if entered.size else math.nan
                out[f"failsafe_entry_s{sfx}"] = t_in - e.time_s
                left = np.flatnonzero((t >= max(t_end, t_in)) & ~fs) if entered.size else []
                out[f"failsafe_exit_s{sfx}"] = float(t[left[0]]) - t_end if len(left) else math.nan
            nxt = [u.time_s for u in upsets if u.time_s > e.time_s]
            sel = (t >= t_end) & (t < (nxt[0] if nxt else math.inf))
            out[f"recovery_time_s{sfx}"] = _back_for_good(t[sel], err[sel], band) - t_end
        whole = compute_metrics(rec)
        for key in ("elevator_tv_radps", "peak_elevator_rad", "peak_pitch_rad"):
            out[key] = getattr(whole, key)
        return out

    target = next((float(e.params["depth_m"]) for e in scenario.events
                   if e.kind == "depth_target"), None)  # fmt: skip
    if target is None:
        raise ValueError(
            f"scenario {scenario.name!r} has no depth_target: nothing to judge as a hold"
        )
    detail = f"target {target:g} m" + "".join(
        f"; {e.kind} {e.time_s:g}-{_upset_end_s(e):g} s" for e in upsets
    )
    section = Section(
        title=f"hold {target:g} m",
        detail=detail,
        criteria=tuple(crit),
        measure=measure,
        bands=(
            Band(0.0, scenario.duration_s, target - band, target + band, f"+-{band:g} m hold band"),
        ),
        deadlines=tuple(
            Deadline(_upset_end_s(e) + spec.recovery_max_s, "recovery limit")
            for e in upsets
            if _upset_end_s(e) + spec.recovery_max_s <= scenario.duration_s
        ),
    )
    words = (
        f"the depth held at its target: every error within {band:g} m and RMS <= "
        f"{spec.steady_rms_max_m:g} m outside each upset's allowance (the upset to "
        f"{spec.recovery_max_s:g} s after its end); per sensor dropout the failsafe entered "
        f"within stale_s + {limits.failsafe_margin_ticks} ticks = {entry_max:.3g} s of the data "
        f"stopping and left within resume_ticks + {limits.failsafe_margin_ticks} ticks = "
        f"{exit_max:.3g} s of them returning; after each upset back within {band:g} m for good "
        f"within {spec.recovery_max_s:g} s of its end"
    )
    return words, [section]


def _back_for_good(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time from which ``|err| <= band`` to the last sample (NaN if never, or none)."""
    out = ~(np.abs(err) <= band)
    if t.size == 0 or out[-1]:
        return math.nan
    idx = np.flatnonzero(out)
    return float(t[idx[-1] + 1]) if idx.size else float(t[0])


# --- authority -------------------------------------------------------------------------


def has_monitor(rec: Record) -> bool:
    """Whether the run's controller has a stern-plane monitor (its estimate is recorded)."""
    eff = np.asarray(rec.get("authority_effectiveness", []), dtype=float)
    health = np.asarray(rec.get("authority_health", []), dtype=float)
    return bool(np.isfinite(eff).any() or (health[np.isfinite(health)] > 0).any())


def _authority_plan(scenario: Scenario, limits: Limits) -> tuple[str, list[Section]]:
    faults = [e for e in scenario.events if e.kind in FIN_FAULTS]
    if not faults:
        raise ValueError(
            f"scenario {scenario.name!r} has no fin fault: nothing to judge as authority"
        )
    fault = faults[0]
    expected = 1 if fault.kind == "fin_gain" else 2
    crit = (
        Criterion("no_false_alarm", "alarms_before_fault", 0.0, "ticks"),
        Criterion("detection", "detection_time_s", limits.detection_max_s, "s"),
    )

    def measure(rec: Record) -> dict[str, Any]:
        t = np.asarray(rec["t_s"], dtype=float)
        h = np.asarray(rec.get("authority_health", np.zeros_like(t)), dtype=float)
        h = np.where(np.isfinite(h), h, 0.0)
        after = t >= fault.time_s
        found = np.flatnonzero(after & (h >= expected))
        worst = int(h[after].max()) if after.any() else 0
        whole = compute_metrics(rec)
        return {
            "fault_time_s": fault.time_s,
            "alarms_before_fault": float(np.count_nonzero(h[~after] > 0)),
            "authority_verdict": HEALTH_WORDS[min(max(worst, 0), 2)],
            "detection_time_s": float(t[found[0]]) - fault.time_s if found.size else math.nan,
            "peak_elevator_rad": whole.peak_elevator_rad,
            "peak_pitch_rad": whole.peak_pitch_rad,
        }

    section = Section(
        deadlines=(
            Deadline(
                fault.time_s + limits.detection_max_s,
                f"detection limit ({limits.detection_max_s:g} s)",
                panel="authority",
            ),
        ),
        title=f"{fault.kind} at {fault.time_s:g} s",
        detail=f"expected verdict {HEALTH_WORDS[expected]}" + (" or lost" if expected == 1 else ""),
        criteria=crit,
        measure=measure,
    )
    words = (
        f"the stern-plane authority monitor on the fin fault ({fault.kind} at {fault.time_s:g} "
        f"s): no alarm before it, and {HEALTH_WORDS[expected]}"
        + (" or worse" if expected == 1 else "")
        + f" within {limits.detection_max_s:g} s of it (docs/control.md section 11); a "
        "controller without a monitor (pid) is not judged"
    )
    return words, [section]


# --- none, plan, evaluate --------------------------------------------------------------


def _none_plan(spec: Spec) -> tuple[str, list[Section]]:
    def measure(rec: Record) -> dict[str, Any]:
        return spec.metrics(rec, ()).as_dict()

    return "nothing (judge: none): the metrics only", [Section("metrics", "", (), measure)]


def plan(
    scenario: Scenario,
    plant: PlantConfig,
    theta_max_rad: float,
    spec: Spec | None = None,
    limits: Limits | None = None,
    times: ServiceTimes | None = None,
) -> Plan:
    """The judgement of ``scenario`` (its ``judge``, ``auto`` resolved) with its sections.

    Raises ValueError naming the scenario when its events do not fit the judgement it
    declares (``steps`` without a depth change, ``authority`` without a fin fault).
    """
    spec, limits, times = spec or Spec(), limits or Limits(), times or ServiceTimes()
    kind = resolve(scenario)
    if kind == "steps":
        words, sections = _steps_plan(scenario, plant, theta_max_rad, spec)
    elif kind == "hold":
        words, sections = _hold_plan(scenario, spec, limits, times)
    elif kind == "authority":
        words, sections = _authority_plan(scenario, limits)
    else:
        words, sections = _none_plan(spec)
    return Plan(kind, words, tuple(sections))


def evaluate(p: Plan, rec: Record) -> Verdict:
    """Measure every section of ``p`` on one run's record and judge its criteria."""
    metrics, passes = [], []
    for s in p.sections:
        m = s.measure(rec)
        metrics.append(m)
        judged = s.criteria and not (p.kind == "authority" and not has_monitor(rec))
        passes.append({c.name: c.passed(m) for c in s.criteria} if judged else None)
    return Verdict(tuple(metrics), tuple(passes))


def as_json(p: Plan, verdict: Verdict) -> dict[str, Any]:
    """One run's verdict for ``metrics.json``: the judgement, each section's metrics and passes."""

    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    return {
        "judged": p.kind,
        "meets_spec": verdict.meets,
        "sections": [
            {
                "title": s.title,
                "metrics": {k: clean(v) for k, v in m.items()},
                "limits": {c.metric: c.limit for c in s.criteria},
                "pass": ok,
            }
            for s, m, ok in zip(p.sections, verdict.metrics, verdict.passes, strict=True)
        ],
    }


def section_rows(
    p: Plan, verdicts: Mapping[str, Verdict]
) -> list[tuple[Section, list[str], Sequence[dict[str, Any]]]]:
    """Per section: the metric keys worth a row (a criterion's, or defined for some run)."""
    out = []
    for i, s in enumerate(p.sections):
        per_run = [v.metrics[i] for v in verdicts.values()]
        judged = {c.metric for c in s.criteria}
        keys = list(per_run[0]) if per_run else []
        shown = [
            k for k in keys
            if k in judged or any(not (isinstance(m.get(k), float) and math.isnan(m[k]))
                                  for m in per_run)
        ]  # fmt: skip
        out.append((s, shown, per_run))
    return out
