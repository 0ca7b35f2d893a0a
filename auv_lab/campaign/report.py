"""report.md of a campaign, with its plots (matplotlib is imported here only).

Plots: the pass share per controller with its 95 % Wilson interval; how many runs
failed each criterion; pass/fail over surge speed x net buoyancy (when both vary);
the distributions of settling / bound, overshoot, steady RMS and recovery time, with
the runs whose metric is undefined drawn at a ceiling and counted, not left out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from auv_lab.campaign.config import Campaign
from auv_lab.campaign.results import number
from auv_lab.report import controller_color, describe_scenario, save_figure
from auv_lab.spec import CRITERIA
from auv_lab.spec import describe as describe_spec

DISTRIBUTIONS = (
    ("settling_ratio", "settling time / bound T", "limit"),
    ("overshoot_m", "overshoot (m)", "overshoot_max_m"),
    ("steady_rms_final_m", "final steady RMS (m)", "steady_rms_max_m"),
    ("recovery_time_s", "recovery after the event (s)", "recovery_max_s"),
)


def plot_share(summary: Mapping[str, Any], path: Path) -> Path:
    """Pass share per controller with its 95 % Wilson interval (:func:`share_figure`)."""
    return save_figure(share_figure(summary), path)


def share_figure(summary: Mapping[str, Any]) -> plt.Figure:
    """Pass share per controller with its 95 % Wilson interval; each bar's share and case
    count under its name, clear of the interval's bar."""
    per = summary["controllers"]
    names = [n for n in per if per[n]["cases"]]
    share = np.array([per[n]["share"] for n in names]) * 100
    lo = np.array([per[n]["wilson95"][0] for n in names]) * 100
    hi = np.array([per[n]["wilson95"][1] for n in names]) * 100
    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=110)
    x = np.arange(len(names))
    ax.bar(x, share, color=[controller_color(n) for n in names], alpha=0.85)
    ax.errorbar(
        x,
        share,
        yerr=[np.clip(share - lo, 0, None), np.clip(hi - share, 0, None)],
        fmt="none",
        ecolor="k",
        capsize=6,
    )
    ax.set_xticks(x, [f"{n}\n{share[i]:.0f} % of {per[n]['cases']}" for i, n in enumerate(names)])
    ax.set_ylim(0, 105)
    ax.set_ylabel("cases meeting the spec (%)")
    ax.set_title("Pass share with 95 % Wilson interval")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def plot_failed_criteria(summary: Mapping[str, Any], path: Path) -> Path:
    """How many runs failed each criterion (:func:`failed_criteria_figure`)."""
    return save_figure(failed_criteria_figure(summary), path)


def failed_criteria_figure(summary: Mapping[str, Any]) -> plt.Figure:
    """How many runs failed each criterion, per controller (a run may fail several); the
    count axis has whole-number ticks."""
    per = summary["controllers"]
    names = list(per)
    crit = list(CRITERIA)
    x = np.arange(len(crit))
    width = 0.8 / max(1, len(names))
    fig, ax = plt.subplots(figsize=(7.0, 3.4), dpi=110)
    for k, n in enumerate(names):
        counts = [per[n]["failed"][c] for c in crit]
        ax.bar(
            x + (k - (len(names) - 1) / 2) * width,
            counts,
            width,
            color=controller_color(n),
            label=n,
        )
    ax.set_xticks(x, [c.replace("_", " ") for c in crit])
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("runs failing it")
    ax.set_title("Failed criteria")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def plot_scatter(
    rows: Sequence[Mapping[str, str]], controllers: Sequence[str], path: Path
) -> Path | None:
    """Pass (o) / fail (x) over surge speed x net buoyancy, one panel per controller."""
    if not rows or "speed_mps" not in rows[0] or "net_buoyancy_n" not in rows[0]:
        return None
    fig, axes = plt.subplots(
        1, len(controllers), figsize=(3.6 * len(controllers), 3.4), dpi=110, squeeze=False
    )
    for ax, name in zip(axes[0], controllers, strict=True):
        mine = [r for r in rows if r["controller"] == name]
        styles = ((True, "o", controller_color(name), "pass"), (False, "x", "tab:red", "fail"))
        for ok, marker, colour, label in styles:
            sel = [r for r in mine if (r["passed"] == "true") == ok]
            ax.scatter(
                [number(r["speed_mps"]) for r in sel],
                [number(r["net_buoyancy_n"]) for r in sel],
                marker=marker,
                s=14,
                color=colour,
                label=f"{label} ({len(sel)})",
                alpha=0.8,
            )
        ax.set_title(name)
        ax.set_xlabel("surge speed (m/s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0][0].set_ylabel("net buoyancy (N, + rises)")
    return save_figure(fig, path)


def plot_distributions(
    rows: Sequence[Mapping[str, str]], controllers: Sequence[str], campaign: Campaign, path: Path
) -> Path:
    """Box plots of the metrics with their limits (:func:`distributions_figure`)."""
    return save_figure(distributions_figure(rows, controllers, campaign), path)


def distributions_figure(
    rows: Sequence[Mapping[str, str]], controllers: Sequence[str], campaign: Campaign
) -> plt.Figure:
    """Box plots of settling / bound, overshoot, final steady RMS and recovery, with limits.

    A run whose metric is undefined (never settled, never recovered) is worse than any
    defined one: it is drawn at a ceiling above every defined value and the limit (a dotted
    line, "undefined"), counted in the box's statistics there, and annotated per controller
    ("5 of 20 undefined"), so a controller that often never recovers does not look better
    for it.
    """
    fig, axes = plt.subplots(1, len(DISTRIBUTIONS), figsize=(13.0, 3.8), dpi=110)
    for ax, (key, label, limit) in zip(axes, DISTRIBUTIONS, strict=True):
        bound = campaign.spec.settle_factor if limit == "limit" else getattr(campaign.spec, limit)
        values = [
            np.array([number(r.get(key, "")) for r in rows if r["controller"] == name])
            for name in controllers
        ]
        finite = np.concatenate([v[np.isfinite(v)] for v in values] + [np.array([bound])])
        ceiling = float(finite.max()) * 1.15 if finite.max() > 0 else 1.0
        missing = [int((~np.isfinite(v)).sum()) for v in values]
        data = [np.where(np.isfinite(v), v, ceiling) for v in values]
        box = ax.boxplot(data, showfliers=True, patch_artist=True)
        ax.set_xticks(range(1, len(controllers) + 1), controllers)
        for patch, name in zip(box["boxes"], controllers, strict=True):
            patch.set_facecolor(controller_color(name))
            patch.set_alpha(0.6)
        ax.axhline(bound, color="tab:red", ls="--", lw=1.0, label="spec limit")
        if any(missing):
            ax.axhline(ceiling, color="k", ls=":", lw=1.0, label="undefined (drawn here)")
            for i, (m, v) in enumerate(zip(missing, values, strict=True)):
                if m:
                    ax.annotate(
                        f"{m} of {v.size}\nundefined", (i + 1, ceiling), xytext=(0, 4),
                        textcoords="offset points", ha="center", va="bottom", fontsize=7,
                    )  # fmt: skip
            ax.set_ylim(top=ceiling * 1.25)
        ax.set_title(label, fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    return fig


def _pct(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.1f} %"


def share_table(summary: Mapping[str, Any]) -> str:
    """Markdown: controller, cases, passed, share and its 95 % Wilson interval, errors, and
    the passes among the plants that can settle in time within the pitch limit at all, and
    among the plants with a heave coupling ratio below 1 and of 1 or more."""
    lines = [
        "| controller | cases | passed | share | 95 % interval | errors | passed of attainable "
        "| passed, coupling < 1 | passed, coupling >= 1 |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    for name, s in summary["controllers"].items():
        lo, hi = s["wilson95"] or (None, None)
        attainable = s["cases"] - s.get("unattainable", 0)
        coupled, passed_coupled = s.get("coupled", 0), s.get("passed_coupled", 0)
        lines.append(
            f"| {name} | {s['cases']} | {s['passed']} | {_pct(s['share'])} | "
            f"{_pct(lo)} - {_pct(hi)} | {s['errors']} | "
            f"{s.get('passed_of_attainable', s['passed'])}/{attainable} | "
            f"{s['passed'] - passed_coupled}/{s['cases'] - coupled} | "
            f"{passed_coupled}/{coupled} |"
        )
    return "\n".join(lines)


def _varied_text(campaign: Campaign) -> list[str]:
    out = []
    for v in campaign.vary:
        if v.dist == "constant":
            out.append(f"`{v.name}` = {v.args[0]}")
        elif v.dist in ("uniform", "normal"):
            args = ", ".join(f"{a:g}" for a in v.args)
            out.append(f"`{v.name}` {v.dist}({args})")
        else:
            out.append(f"`{v.name}` {v.dist} of {list(v.args)}")
    return out


def write_report(
    campaign: Campaign,
    out_dir: Path,
    rows: Sequence[Mapping[str, str]],
    summary: Mapping[str, Any],
) -> Path:
    """report.md and its PNGs in ``out_dir``."""
    controllers = list(campaign.controllers)
    share = plot_share(summary, out_dir / "share.png")
    failed = plot_failed_criteria(summary, out_dir / "failed_criteria.png")
    scatter = plot_scatter(rows, controllers, out_dir / "speed_buoyancy.png")
    spread = plot_distributions(rows, controllers, campaign, out_dir / "metrics.png")
    plots: list[tuple[Path, str]] = [
        (share, "Share of cases meeting the fair spec; bars: 95 % Wilson intervals."),
        (failed, "Runs failing each criterion (one run may fail several)."),
    ]
    if scatter is not None:
        plots.append((scatter, "Pass (o) and fail (x) over surge speed and net buoyancy."))
    plots.append(
        (
            spread,
            "Metric distributions per controller; dashed red: the spec's limit; runs whose "
            "metric is undefined (never settled, never recovered) are drawn at the dotted "
            'ceiling, counted in the box there and annotated ("5 of 20 undefined").',
        )
    )
    errors = [r for r in rows if r["error"]]
    parts = [
        f"# Campaign {campaign.name}",
        "",
        campaign.description or "",
        "",
        f"{campaign.cases} cases, seed {campaign.seed}, mode {summary['mode']}, "
        f"{campaign.tick_hz:g} Hz; varied: " + ("; ".join(_varied_text(campaign)) or "nothing"),
        "",
        f"**Scenario** `{campaign.scenario_path.name}` as written (each plant's events after "
        "the step are then moved by the fair spec): " + describe_scenario(campaign.scenario),
        "",
        share_table(summary),
        "",
        "**Spec** (docs/campaigns.md): " + describe_spec(campaign.spec),
        "",
    ]
    if errors:
        parts.append(f"{len(errors)} runs ended in an error (see the `error` column); first:")
        parts.append(f"`case {errors[0]['case']} {errors[0]['controller']}: {errors[0]['error']}`")
        parts.append("")
    for path, caption in plots:
        parts += [f"![{path.stem}]({path.name})", "", f"*{caption}*", ""]
    page = out_dir / "report.md"
    page.write_text("\n".join(parts), encoding="utf-8")
    return page
