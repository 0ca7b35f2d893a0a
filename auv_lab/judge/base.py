"""The judgement's parts: criteria, sections, plans and verdicts (auv_lab.judge)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_common.settings import param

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
        doc="fin fault to the monitor's verdict (docs/authority.md: within 3 s)",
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
