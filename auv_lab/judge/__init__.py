"""What ``auv-experiment`` judges a run by: the judgement its scenario declares.

A scenario's ``judge:`` field (:data:`sitl.scenario.JUDGEMENTS`) says what the scenario is
for, and :func:`plan` turns it into one or more *sections*, each with its own metrics and
criteria (a criterion passes when its metric is finite and at most its limit):

* ``steps``: each depth change, with the fair step spec of :mod:`auv_lab.spec` at the
  speed and current *that step* sees (:func:`pitch_limited_bound_s`);
* ``hold``: the depth held at its target outside each upset's allowance, and per sensor
  dropout the failsafe's entry, exit and recovery;
* ``authority``: no alarm before a fin fault, the expected verdict within
  :attr:`Limits.detection_max_s` of it (a controller without a monitor is not judged);
* ``none``: the metrics of :mod:`auv_lab.metrics`, no criteria.

Windows and limits: docs/campaigns.md, "The single-run report" (vehicle time throughout).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from auv_lab.judge.authority import authority_plan, has_monitor
from auv_lab.judge.base import (
    CONDITIONS,
    FAILSAFE_UPSETS,
    FIN_FAULTS,
    HEALTH_WORDS,
    Band,
    Criterion,
    Deadline,
    Limits,
    Plan,
    Record,
    Section,
    ServiceTimes,
    Verdict,
)
from auv_lab.judge.hold import hold_plan
from auv_lab.judge.steps import Step, attainable_s, depth_steps, pitch_limited_bound_s, steps_plan
from auv_lab.spec import Spec
from sitl.scenario import JUDGEMENTS, Scenario
from sitl.vehicle_config import PlantConfig

__all__ = [
    "CONDITIONS", "FAILSAFE_UPSETS", "FIN_FAULTS", "HEALTH_WORDS", "Band", "Criterion",
    "Deadline", "Limits", "Plan", "Record", "Section", "ServiceTimes", "Step", "Verdict",
    "as_json", "attainable_s", "depth_steps", "evaluate", "has_monitor", "pitch_limited_bound_s",
    "plan", "resolve", "section_rows",
]  # fmt: skip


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
        words, sections = steps_plan(scenario, plant, theta_max_rad, spec)
    elif kind == "hold":
        words, sections = hold_plan(scenario, spec, limits, times)
    elif kind == "authority":
        words, sections = authority_plan(scenario, limits)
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
