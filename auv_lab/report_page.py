"""The report's words: the scenario in words, the judged metrics table and report.md.

Kept apart from the plots (:mod:`auv_lab.report`, which re-exports these) so the text of
a report needs no figure code; matplotlib is not imported here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from auv_lab import judge
from sitl.scenario import Scenario


def _fmt(value: object) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.3g}"
    return str(value)


_EVENT_WORDS = {
    "depth_target": lambda p: f"depth target {p['depth_m']:g} m",
    "scale_coefficients": lambda p: (
        f"every hydrodynamic coefficient x{p['factor']:g}"
        + ("" if p.get("added_mass", True) else " (added mass kept)")
    ),
    "displace_depth": lambda p: f"vehicle displaced {p['delta_m']:+g} m in depth",
    "set_speed": lambda p: f"surge speed set to {p['speed_mps']:g} m/s",
    "current": lambda p: (
        f"current {p['vertical_mps']:g} m/s down and {p['horizontal_mps']:g} m/s ahead"
    ),
    "buoyancy": lambda p: f"net buoyancy {p['net_buoyancy_n']:+g} N",
    "sensor_dropout": lambda p: f"{p['sensor']} sensors drop out for {p['duration_s']:g} s",
    "sensor_freeze": lambda p: f"{p['sensor']} sensors freeze for {p['duration_s']:g} s",
    "sensor_glitch": lambda p: f"one {p['sensor']} sample offset by {p['magnitude']:g}",
    "link_loss": lambda p: f"MAVLink link down for {p['duration_s']:g} s",
}


def describe_scenario(scenario: Scenario) -> str:
    """The scenario in words: length, noise, initial state, then its events by time."""
    init = scenario.initial
    start = []
    if init.depth_m is not None:
        start.append(f"at {init.depth_m:g} m")
    if init.pitch_rad is not None:
        start.append(f"pitch {math.degrees(init.pitch_rad):g} deg")
    if init.speed_mps is not None:
        start.append(f"{init.speed_mps:g} m/s")
    parts = [
        f"{scenario.duration_s:g} s, sensor noise {'on' if scenario.noise else 'off'}"
        + (f"; starts {', '.join(start)}" if start else "")
        + "."
    ]
    times = sorted({e.time_s for e in scenario.events})
    for t in times:
        words = [
            _EVENT_WORDS.get(e.kind, lambda p, k=e.kind: k)(e.params)
            for e in scenario.events
            if e.time_s == t
        ]
        parts.append(f"At {t:g} s: {'; '.join(words)}.")
    return " ".join(parts)


_TO_DEG = 180.0 / math.pi


def _label(key: str) -> tuple[str, float]:
    """How a metric is shown: its name with the unit people read (``_rad`` -> ``_deg``) and
    the factor to that unit. Names keep the project's units-in-names convention."""
    for stored, shown in (("_radps", "_degps"), ("_rad", "_deg")):
        if key.endswith(stored):
            return key[: -len(stored)] + shown, _TO_DEG
    return key, 1.0


def _shown(key: str, value: object) -> str:
    factor = _label(key)[1]
    if isinstance(value, (int, float)) and not isinstance(value, bool) and factor != 1.0:
        value = float(value) * factor
    return _fmt(value)


def metrics_table(plan: judge.Plan, verdicts: Mapping[str, judge.Verdict]) -> str:
    """A Markdown table of what was judged: per section (a step, the hold, the fault) a
    heading row with its figures, then one row per metric (angles in degrees:
    ``peak_pitch_deg``), the limit beside each criterion's and each controller's value with
    pass/fail; a last row says whether each controller meets the whole judgement."""
    names = list(verdicts)
    head = "| metric | spec | " + " | ".join(names) + " |"
    lines = [head, "|---|---|" + "---|" * len(names)]
    for i, (section, keys, per_run) in enumerate(judge.section_rows(plan, verdicts)):
        lines.append(f"| **{section.title}** | {section.detail} |" + " |" * len(names))
        by_metric = {c.metric: c for c in section.criteria}
        for key in keys:
            cells = []
            crit = by_metric.get(key)
            for n, m in zip(names, per_run, strict=True):
                cell = _shown(key, m.get(key))
                passes = verdicts[n].passes[i]
                if crit is not None and passes is not None:
                    cell += " pass" if passes[crit.name] else " **FAIL**"
                cells.append(cell)
            limit = crit.words() if crit is not None else ""
            lines.append(f"| {_label(key)[0]} | {limit} | " + " | ".join(cells) + " |")
    if any(s.criteria for s in plan.sections):
        cells = []
        for n in names:
            meets = verdicts[n].meets
            cells.append("not judged" if meets is None else "yes" if meets else "**no**")
        lines.append(
            f"| **meets the spec** | {plan.kind}: all criteria | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def write_markdown(
    out_dir: Path,
    title: str,
    table: str,
    plots: Sequence[tuple[Path, str]],
    notes: Sequence[str] = (),
) -> Path:
    """``report.md``: notes (the scenario, the spec), the table, every plot with its caption."""
    parts = [f"# {title}", ""]
    parts.extend(f"{n}\n" for n in notes)
    parts += [table, ""]
    for path, caption in plots:
        parts += [f"![{path.stem}]({path.name})", "", f"*{caption}*", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
