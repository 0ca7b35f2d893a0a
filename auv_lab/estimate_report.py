"""Fig. 5 with units and the report's words on it: the online estimate of ``[a1, a2, b]``
against the batch fit over the identifier's own memory window (its 95 % band) and, when
an ``autopilot identify`` fit report is given, against the identification fit (its 95 %
band), with the times the estimate enters each band and stays inside
(:func:`auv_lab.estimation.judge_estimates`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from auv_lab import estimation
from auv_lab.figures import (
    RunData,
    controller_color,
    linestyle,
    mark_events,
    save_figure,
    scenario_title,
)

#: Each parameter's axis label: a1 and a2 are dimensionless coefficients of the paper's
#: pitch difference equation; b is pitch (rad) per fin angle (rad) over one tick squared.
AXIS_LABELS = ("a1 (dimensionless)", "a2 (dimensionless)", "b (rad pitch per rad fin)")


def run_speed_mps(run: RunData, fallback_mps: float) -> float:
    """The speed the run flew at (median of the record's ``speed_mps``), else ``fallback``."""
    u = np.asarray(run.record.get("speed_mps", []), dtype=float)
    u = u[np.isfinite(u)]
    return float(np.median(u)) if u.size else fallback_mps


def identified_for(run: RunData, fit_report: Mapping[str, object]) -> estimation.IdentifiedBand:
    """The identification fit's band at the run's speed (the record's; without one, the
    fit's first speed) and tick period."""
    paper = fit_report.get("structures", {}).get("paper", {})  # type: ignore[attr-defined]
    speeds = paper.get("speeds_mps") or [math.nan]
    speed = run_speed_mps(run, float(speeds[0]))
    if not math.isfinite(speed):
        raise ValueError("no speed: the record has no speed_mps and the fit report no speeds_mps")
    dt = estimation.tick_period_s(np.asarray(run.record["t_s"], dtype=float))
    return estimation.identified_band(fit_report, speed, dt)


def judgements(
    run: RunData, memory_s: float, fit_report: Mapping[str, object] | None = None
) -> tuple[estimation.WindowedFit, estimation.IdentifiedBand | None, list]:
    """(windowed fit, identification band or None, per-segment judgements) of ``run``,
    split at its disturbance events after the start."""
    wf = estimation.windowed_fit(run.record, memory_s)
    ident = None if fit_report is None else identified_for(run, fit_report)
    bounds = [t for t in run.event_times_s if t > 0.0]
    return wf, ident, estimation.judge_estimates(run.record, wf, bounds, ident)


def plot_estimate_band(
    runs: Sequence[RunData],
    path: Path,
    memory_s: float,
    scenario: str = "",
    fit_report: Mapping[str, object] | None = None,
) -> Path:
    """:func:`estimate_band_figure` written to ``path``."""
    return save_figure(estimate_band_figure(runs, memory_s, scenario, fit_report), path)


def estimate_band_figure(
    runs: Sequence[RunData],
    memory_s: float,
    scenario: str = "",
    fit_report: Mapping[str, object] | None = None,
) -> plt.Figure:
    """Fig. 5 with units: per parameter, the online estimate (thick), the windowed fit (thin)
    and its 95 % band (shaded), and the identification fit (grey dashed) and its 95 % band
    (hatched) when ``fit_report`` is given."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.0), dpi=110, sharex=True)
    what = f"online estimate vs the {memory_s:g} s windowed fit" + (
        " and the identification fit" if fit_report is not None else ""
    )
    fig.suptitle(scenario_title(what + ", 95 % bands", scenario, "Fig. 5"), fontsize=9)
    shown: list[list[np.ndarray]] = [[], [], []]  # what each panel's range must hold
    for i, run in enumerate(runs):
        wf, ident, _ = judgements(run, memory_s, fit_report)
        t = np.asarray(run.record["t_s"], dtype=float)
        c = controller_color(run.controller)
        for j, (ax, name) in enumerate(zip(axes, estimation.PARAMS, strict=True)):
            lo, hi = wf.paper[:, j] - wf.half95[:, j], wf.paper[:, j] + wf.half95[:, j]
            band = np.concatenate([lo, hi])
            band = band[np.isfinite(band)]
            if band.size:  # the band's first seconds (a window filling) may run off the panel
                shown[j].append(np.percentile(band, [2.0, 98.0]))
            shown[j].append(np.asarray(run.record[name], dtype=float))
            ax.fill_between(t, lo, hi, color=c, alpha=0.18, lw=0.0,
                            label=f"{run.controller} windowed fit, 95 %")  # fmt: skip
            ax.plot(t, wf.paper[:, j], color=c, lw=0.6, alpha=0.8)
            if ident is not None:
                v, h = ident.paper[j], ident.half95[j]
                words = f"identification fit at {ident.speed_mps:g} m/s, 95 %"
                ax.fill_between(t[[0, -1]], v - h, v + h, facecolor="0.6", alpha=0.35,
                                edgecolor="0.3", hatch="///", lw=0.0,
                                label=words if i == 0 else None)  # fmt: skip
                ax.axhline(v, color="0.3", ls="--", lw=0.8)
                shown[j].append(np.array([v - h, v + h]))
            ax.plot(t, np.asarray(run.record[name], dtype=float), linestyle(run.controller),
                    color=c, lw=1.2, label=f"{run.controller} online estimate")  # fmt: skip
    for ax, label, values in zip(axes, AXIS_LABELS, shown, strict=True):
        v = np.concatenate(values) if values else np.array([])
        v = v[np.isfinite(v)]
        if v.size and np.ptp(v) > 0.0:
            pad = 0.08 * float(np.ptp(v))
            ax.set_ylim(float(v.min()) - pad, float(v.max()) + pad)
        ax.grid(True, alpha=0.3)
        ax.set_ylabel(label, fontsize=8)
        mark_events(ax, runs)
        ax.legend(loc="best", fontsize=6)
    axes[-1].set_xlabel("time (s)")
    return fig


def _times(bt: estimation.BandTimes) -> str:
    first = "never" if math.isinf(bt.first_inside_s) else f"{bt.first_inside_s:.1f} s"
    stays = "never" if math.isinf(bt.stays_inside_s) else f"{bt.stays_inside_s:.1f} s"
    return f"{100 * bt.share_inside:.0f} % inside, enters {first}, stays from {stays}"


def band_text(
    runs: Sequence[RunData], memory_s: float, fit_report: Mapping[str, object] | None = None
) -> str:
    """The report's words on the bands: per run, segment and parameter, the share of ticks
    inside, the first entry and from when the estimate stays inside ('never': outside at
    the segment's end), times after the segment's start."""
    parts = []
    for run in runs:
        _, ident, judged = judgements(run, memory_s, fit_report)
        for seg in judged:
            bands = [("windowed fit", seg.windowed)]
            if seg.identified is not None:
                bands.append(("identification fit", seg.identified))
            for what, times in bands:
                each = "; ".join(f"{n} {_times(times[n])}" for n in estimation.PARAMS)
                parts.append(f"{run.controller}, {seg.start_s:g}-{seg.end_s:g} s, {what}: {each}.")
    head = f"**Estimates in the 95 % bands** (Fig. 5 with units; windowed fit over {memory_s:g} s"
    if fit_report is not None and runs:
        ident = identified_for(runs[0], fit_report)
        v, h = ident.paper, ident.half95
        head += (
            f"; identification fit at {ident.speed_mps:g} m/s: a1 {v[0]:.4f} +- {h[0]:.4f}, "
            f"a2 {v[1]:.4f} +- {h[1]:.4f}, b {v[2]:.5f} +- {h[2]:.5f}"
        )
    return head + "): " + " ".join(parts)
