"""``judge: hold``: the depth held at its target through sensor or link loss."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auv_lab.judge.base import (
    CONDITIONS,
    FAILSAFE_UPSETS,
    Band,
    Criterion,
    Deadline,
    Limits,
    Record,
    Section,
    ServiceTimes,
)
from auv_lab.metrics import compute_metrics
from auv_lab.spec import Spec
from sitl.scenario import Event, Scenario


def _upset_end_s(e: Event) -> float:
    d = e.params.get("duration_s")
    return e.time_s + (float(d) if isinstance(d, (int, float)) else 0.0)


def hold_plan(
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
