"""``judge: steps``: each depth change against the fair step spec at its own conditions."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from auv_lab.judge.base import CONDITIONS, Band, Criterion, Deadline, Record, Section
from auv_lab.metrics import compute_metrics
from auv_lab.spec import Spec, pitch_limited_settling_s
from sitl.scenario import Event, Scenario
from sitl.vehicle_config import PlantConfig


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


def steps_plan(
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
