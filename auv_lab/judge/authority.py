"""``judge: authority``: the stern-plane monitor's verdict on a fin fault and its timing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auv_lab.judge.base import (
    FIN_FAULTS,
    HEALTH_WORDS,
    Criterion,
    Deadline,
    Limits,
    Record,
    Section,
)
from auv_lab.metrics import compute_metrics
from sitl.scenario import Scenario


def has_monitor(rec: Record) -> bool:
    """Whether the run's controller has a stern-plane monitor (its estimate is recorded)."""
    eff = np.asarray(rec.get("authority_effectiveness", []), dtype=float)
    health = np.asarray(rec.get("authority_health", []), dtype=float)
    return bool(np.isfinite(eff).any() or (health[np.isfinite(health)] > 0).any())


def authority_plan(scenario: Scenario, limits: Limits) -> tuple[str, list[Section]]:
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
        + f" within {limits.detection_max_s:g} s of it (docs/authority.md); a "
        "controller without a monitor (pid) is not judged"
    )
    return words, [section]
