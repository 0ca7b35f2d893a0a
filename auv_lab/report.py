"""The experiment report: the paper's Figs. 2-5 (depth, pitch, elevator, parameter
estimation error) plus the sliding variable, with controllers overlaid, the judgement's
bands and limits drawn; the Markdown page (the scenario in words, what was judged with
each criterion's pass/fail, every plot with its caption) is :mod:`auv_lab.report_page`,
re-exported here.

Plots are drawn from flight records (what the service saw and did) and the SITL's
ground truth (what the vehicle really did); the one thing computed here is Fig. 5's
reference, the effective parameters: a batch fit of the identifier's regression to the
record's own columns (:mod:`auv_lab.estimation`).
Each controller has its own colour *and* line style (asmc solid blue, smc dashed
orange, pid dash-dot green), so the two sliding-mode controllers, which fly almost
alike, stay apart in print and for colour-blind readers; the scenario's disturbance
events are marked on every time plot; angles are in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from autopilot.control.identifier import IdentifierConfig
from auv_lab import estimate_report, estimation, judge
from auv_lab.figures import COLORS as COLORS
from auv_lab.figures import LINESTYLES as LINESTYLES
from auv_lab.figures import RunData as RunData
from auv_lab.figures import controller_color as controller_color
from auv_lab.figures import linestyle, mark_events, scenario_title
from auv_lab.figures import save_figure as save_figure
from auv_lab.report_page import describe_scenario as describe_scenario
from auv_lab.report_page import metrics_table as metrics_table
from auv_lab.report_page import write_markdown as write_markdown


def _figure(title: str, ylabel: str) -> tuple[plt.Figure, plt.Axes]:
    fig, ax = plt.subplots(figsize=(8.0, 3.6), dpi=110)
    ax.set_title(title)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _plot_words(label: str) -> str:
    """A judgement's label as a plot shows it (``+-`` as the sign)."""
    return label.replace("+-", "\u00b1")


def _draw_guides(ax: plt.Axes, plan: judge.Plan | None) -> None:
    """The judgement's tolerance bands (shaded) and settling limits (dashed verticals)."""
    if plan is None:
        return
    colours = {"settling limit": "tab:red", "recovery limit": "tab:purple"}
    shades = (("0.5", 0.2), ("tab:purple", 0.35))  # the step's band, then the recovery's
    labelled: set[str] = set()
    shade_of: dict[str, tuple[str, float]] = {}
    for section in plan.sections:
        for b in section.bands:
            shade, alpha = shade_of.setdefault(b.label, shades[min(len(shade_of), len(shades) - 1)])
            ax.fill_between(
                [b.start_s, b.end_s], b.lo_m, b.hi_m, color=shade, alpha=alpha, lw=0.0,
                label=None if b.label in labelled else _plot_words(b.label),
            )  # fmt: skip
            labelled.add(b.label)
        for d in section.deadlines:
            if d.panel != "depth":
                continue
            ax.axvline(
                d.time_s, color=colours.get(d.label, "tab:red"), ls="--", lw=1.0, alpha=0.8,
                label=None if d.label in labelled else d.label,
            )  # fmt: skip
            labelled.add(d.label)


def plot_depth(
    runs: Sequence[RunData], path: Path, scenario: str = "", plan: judge.Plan | None = None
) -> Path:
    """Fig. 2 (:func:`depth_figure`) written to ``path``."""
    return save_figure(depth_figure(runs, scenario, plan), path)


def depth_figure(
    runs: Sequence[RunData], scenario: str = "", plan: judge.Plan | None = None
) -> plt.Figure:
    """Fig. 2: desired and real depth (depth axis down, as a vehicle dives), with the
    judgement's tolerance band and settling limit (:func:`_draw_guides`)."""
    title = scenario_title("depth response", scenario, "Fig. 2")
    zoom = _settled_view(plan)
    if zoom is None:
        fig, ax = _figure(title, "depth (m, down)")
    else:  # one step: its bands are centimetres on a 10 m axis, so a zoomed panel below
        fig, (ax, near) = plt.subplots(
            2, 1, figsize=(8.0, 5.6), dpi=110, sharex=True, height_ratios=(1.6, 1.0)
        )
        ax.set_title(title)
        ax.set_ylabel("depth (m, down)")
        ax.grid(True, alpha=0.3)
        _depth_lines(near, runs, label=False)
        _draw_guides(near, plan)
        mark_events(near, runs)
        near.set_ylim(zoom[1], zoom[0])  # depth down
        near.set_ylabel("near the target (m)")
        near.set_xlabel("time (s)")
        near.grid(True, alpha=0.3)
    _depth_lines(ax, runs, label=True)
    ax.plot([], [], ":", color="0.3", lw=0.9, label="governor reference (dotted)")
    _draw_guides(ax, plan)
    mark_events(ax, runs)
    ax.invert_yaxis()
    ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def _depth_lines(ax: plt.Axes, runs: Sequence[RunData], *, label: bool) -> None:
    first = runs[0].record
    ax.plot(first["t_s"], first["target_depth_m"], "k-", lw=1.2, label="target" if label else None)
    for run in runs:
        r = run.record
        c = controller_color(run.controller)
        ax.plot(r["t_s"], r["ref_depth_m"], ":", color=c, lw=0.9, alpha=0.7)
        ax.plot(
            r["t_s"], run.truth_depth_m, linestyle(run.controller), color=c,
            label=run.controller if label else None,
        )  # fmt: skip


def _settled_view(plan: judge.Plan | None) -> tuple[float, float] | None:
    """(z_lo, z_hi) around a single step's target, wide enough for its bands; None for
    anything else (several steps, a hold, a fault)."""
    if plan is None or plan.kind != "steps" or len(plan.sections) != 1:
        return None
    bands = plan.sections[0].bands
    if not bands:
        return None
    target = 0.5 * (bands[0].lo_m + bands[0].hi_m)
    half = 2.0 * max(0.5 * (b.hi_m - b.lo_m) for b in bands)
    return target - half, target + half


def plot_pitch(
    runs: Sequence[RunData], path: Path, scenario: str = "", theta_max_rad: float | None = None
) -> Path:
    """Fig. 3 (:func:`pitch_figure`) written to ``path``."""
    return save_figure(pitch_figure(runs, scenario, theta_max_rad), path)


def pitch_figure(
    runs: Sequence[RunData], scenario: str = "", theta_max_rad: float | None = None
) -> plt.Figure:
    """Fig. 3: desired (governor reference) and measured pitch, with the pitch limit."""
    title = scenario_title("pitch response", scenario, "Fig. 3")
    fig, ax = _figure(title, "pitch (deg, nose up +)")
    for run in runs:
        r = run.record
        c = controller_color(run.controller)
        ax.plot(
            r["t_s"],
            np.degrees(r["ref_pitch_rad"]),
            "-",
            color=c,
            lw=0.9,
            alpha=0.6,
            label=f"{run.controller} reference",
        )
        ax.plot(
            r["t_s"], np.degrees(r["pitch_rad"]), linestyle(run.controller), color=c,
            label=run.controller,
        )  # fmt: skip
    if theta_max_rad is not None:
        _mark_limit(ax, theta_max_rad, "pitch limit")
    mark_events(ax, runs)
    ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def _mark_limit(ax: plt.Axes, limit_rad: float, what: str) -> None:
    """Red dashed horizontals at +-``limit_rad`` (drawn in degrees), labelled once."""
    lim = math.degrees(limit_rad)
    for i, y in enumerate((lim, -lim)):
        ax.axhline(
            y, color="tab:red", ls="--", lw=1.0, alpha=0.8,
            label=f"{what} \u00b1{lim:.3g} deg" if i == 0 else None,
        )  # fmt: skip


def plot_elevator(
    runs: Sequence[RunData],
    path: Path,
    scenario: str = "",
    elevator_limit_rad: float | None = None,
) -> Path:
    """Fig. 4 (:func:`elevator_figure`) written to ``path``."""
    return save_figure(elevator_figure(runs, scenario, elevator_limit_rad), path)


def elevator_figure(
    runs: Sequence[RunData], scenario: str = "", elevator_limit_rad: float | None = None
) -> plt.Figure:
    """Fig. 4: stern-plane command, with the law's elevator limit."""
    fig, ax = _figure(
        scenario_title("elevator input", scenario, "Fig. 4"), "stern plane (deg, + = nose down)"
    )
    for run in runs:
        r = run.record
        ax.plot(
            r["t_s"],
            np.degrees(r["elevator_cmd_rad"]),
            linestyle(run.controller),
            color=controller_color(run.controller),
            lw=0.8,
            label=run.controller,
        )
    if elevator_limit_rad is not None:
        _mark_limit(ax, elevator_limit_rad, "elevator limit")
    mark_events(ax, runs)
    ax.legend(loc="best", fontsize=8)
    return fig


def _segment_bounds(run: RunData) -> list[float]:
    """Where the run's model may change: its disturbance events after the start."""
    return [t for t in run.event_times_s if t > 0.0]


def estimation_convergence(run: RunData) -> list[estimation.Convergence]:
    """The identifier's estimate against the effective parameters (batch fit per segment)
    and the 3-state truth (:func:`auv_lab.estimation.convergence`)."""
    return estimation.convergence(run.record, run.true_params, _segment_bounds(run))


def _time_words(t: float) -> str:
    return "never (not within 5 % at the segment's end)" if math.isinf(t) else f"{t:.2f} s"


def plot_estimation_error(runs: Sequence[RunData], path: Path, scenario: str = "") -> Path:
    """Fig. 5 (:func:`estimation_figure`) written to ``path``."""
    return save_figure(estimation_figure(runs, scenario), path)


def estimation_figure(runs: Sequence[RunData], scenario: str = "") -> plt.Figure:
    """Fig. 5: the estimate's error against the effective parameters and the 3-state truth.

    Per parameter of the paper's ``[a1, a2, b]``, in percent: (estimate - the segment's
    effective value)/|effective| (solid; the effective value is the batch fit of the
    identifier's own regression to the segment's data) and (estimate - 3-state
    truth)/|truth| (thin dotted); the shaded band is +-5 %; the legend gives the
    convergence time into it per segment.
    """
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 6.6), dpi=110, sharex=True)
    labels = ("a1 error (%)", "a2 error (%)", "b error (%)")
    fig.suptitle(
        scenario_title("parameter estimation error", scenario, "Fig. 5")
        + ": vs effective (solid), vs 3-state truth (dotted)",
        fontsize=9,
    )
    for run in runs:
        conv = estimation_convergence(run)
        t = np.asarray(run.record["t_s"], dtype=float)
        c = controller_color(run.controller)
        for j, (ax, name) in enumerate(zip(axes, estimation.PARAMS, strict=True)):
            est = np.asarray(run.record[name], dtype=float)
            eff = np.full_like(est, np.nan)
            times = []
            for cv in conv:
                seg = cv.segment
                sel = (t >= seg.start_s) & (t <= seg.end_s)
                eff[sel] = seg.paper[j]
                band = 100.0 * estimation.TOLERANCE
                ax.fill_between([seg.start_s, seg.end_s], -band, band, color=c, alpha=0.12, lw=0.0)
                ct = cv.to_effective_s[name]
                times.append("never" if math.isinf(ct) else f"{ct:.1f} s")
            ax.plot(
                t,
                100.0 * estimation.relative_error(est, eff),
                linestyle(run.controller),
                color=c,
                lw=0.9,
                label=f"{run.controller} vs effective; into 5 %: {', '.join(times)}",
            )
            ax.plot(
                t,
                100.0 * estimation.relative_error(est, run.true_params[:, j]),
                ":",
                color=c,
                lw=0.8,
                label=f"{run.controller} vs 3-state truth",
            )
    for ax, label in zip(axes, labels, strict=True):
        ax.grid(True, alpha=0.3)
        ax.set_ylabel(label, fontsize=8)
        ax.axhline(0.0, color="k", lw=0.6)
        # linear within twice the band, logarithmic beyond: the +-5 % band stays readable
        # beside errors of tens of percent (the b panel's before the first event)
        band = 100.0 * estimation.TOLERANCE
        ax.set_yscale("symlog", linthresh=2.0 * band, linscale=1.5)
        ax.set_yticks([-100.0, -2.0 * band, -band, band, 2.0 * band, 100.0])
        ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        mark_events(ax, runs)
        ax.legend(loc="best", fontsize=6)
    axes[-1].set_xlabel("time (s)")
    return fig


def estimation_text(runs: Sequence[RunData]) -> str:
    """The report's words on Fig. 5: per estimating run and segment, the effective
    parameters, the convergence times into 5 % of them (and of the truth), the errors at
    the segment's end and how well the batch fit pins ``b`` (its standard error)."""
    parts = []
    for run in runs:
        for cv in estimation_convergence(run):
            seg = cv.segment
            a1, a2, b = seg.paper
            conv = "; ".join(
                f"{n} {_time_words(cv.to_effective_s[n])} (truth: {_time_words(cv.to_truth_s[n])})"
                for n in estimation.PARAMS
            )
            ends = ", ".join(
                f"{n} {100 * cv.final_error_effective[n]:+.1f} % / "
                f"{100 * cv.final_error_truth[n]:+.1f} %"
                for n in estimation.PARAMS
            )
            parts.append(
                f"{run.controller}, {seg.start_s:g}-{seg.end_s:g} s: effective "
                f"[a1, a2, b] = [{a1:.4f}, {a2:.4f}, {b:.5f}] (b +- {seg.b_std:.5f}, one "
                f"standard error of the fit; residual {seg.residual_rms_radps:.4f} rad/s); "
                f"into 5 % of effective after {conv}; at the segment's end the error "
                f"vs effective / vs truth: {ends}."
            )
    return "**Estimates** (Fig. 5, after the segment's start): " + " ".join(parts)


def plot_sliding(runs: Sequence[RunData], path: Path, scenario: str = "") -> Path:
    """The sliding variable s = G^T e of the sliding-mode controllers."""
    fig, ax = _figure(scenario_title("sliding variable", scenario), "s (rad/s)")
    for run in runs:
        s = np.asarray(run.record["s"], dtype=float)
        if np.isfinite(s).any():
            ax.plot(
                run.record["t_s"],
                s,
                linestyle(run.controller),
                color=controller_color(run.controller),
                lw=0.8,
                label=run.controller,
            )
    mark_events(ax, runs)
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def authority_changed(run: RunData) -> bool:
    """Whether the stern-plane authority monitor of this run left ``ok`` (a fault run)."""
    h = np.asarray(run.record.get("authority_health", []), dtype=float)
    return bool(np.any(h[np.isfinite(h)] > 0.0))


def plot_authority(
    runs: Sequence[RunData], path: Path, scenario: str = "", plan: judge.Plan | None = None
) -> Path:
    """Fault runs: depth, pitch, stern-plane command and the authority health, stacked."""
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 7.2), dpi=110, sharex=True)
    labels = ("depth (m, down)", "pitch (deg)", "stern plane (deg)", "authority")
    for run in runs:
        r, c, ls = run.record, controller_color(run.controller), linestyle(run.controller)
        t = r["t_s"]
        axes[0].plot(t, run.truth_depth_m, ls, color=c, label=run.controller)
        axes[1].plot(t, np.degrees(r["pitch_rad"]), ls, color=c)
        axes[2].plot(t, np.degrees(r["elevator_cmd_rad"]), ls, color=c, lw=0.8)
        axes[3].step(
            t, r.get("authority_health", np.full_like(t, np.nan)), ls, color=c, where="post"
        )
    axes[0].invert_yaxis()
    axes[3].set_yticks([0, 1, 2], ["ok", "degraded", "lost"])
    axes[3].set_ylim(-0.3, 2.3)
    axes[0].set_title(scenario_title("stern-plane authority", scenario))
    for ax, label in zip(axes, labels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        mark_events(ax, runs)
    for section in plan.sections if plan is not None else ():
        for d in section.deadlines:
            if d.panel == "authority":  # the fault's verdict is due by then
                axes[3].axvline(d.time_s, color="tab:red", ls="--", lw=1.0, label=d.label)
                axes[3].legend(loc="center left", fontsize=8)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return save_figure(fig, path)


def estimates(run: RunData) -> bool:
    """Whether this run's controller estimates the model: its recorded [a1, a2, b] move.

    smc records its fixed nominal model (constant), pid none (NaN); neither estimates.
    """
    for key in ("a1", "a2", "b"):
        x = np.asarray(run.record.get(key, []), dtype=float)
        x = x[np.isfinite(x)]
        if x.size and float(np.ptp(x)) > 0.0:
            return True
    return False


def write_plots(
    runs: Sequence[RunData],
    out_dir: Path,
    scenario: str = "",
    plan: judge.Plan | None = None,
    theta_max_rad: float | None = None,
    elevator_limit_rad: float | None = None,
    fit_report: Mapping[str, object] | None = None,
) -> list[tuple[Path, str]]:
    """Every report figure that applies into ``out_dir``: (path, caption) pairs.

    Titles name ``scenario``; the depth plot draws ``plan``'s bands and settling limits,
    the pitch plot the governor's pitch limit ``theta_max_rad``, the elevator plot the law's
    ``elevator_limit_rad``. The estimation figures are drawn only when some controller
    estimates; ``fit_report`` (an ``autopilot identify`` fit report) adds the
    identification fit's band to Fig. 5 with units.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    events = "dotted verticals: the scenario's disturbance events"
    guides = ""
    if plan is not None:
        shaded = list(dict.fromkeys(b.label for s in plan.sections for b in s.bands))
        dashed = list(
            dict.fromkeys(d.label for s in plan.sections for d in s.deadlines if d.panel == "depth")
        )
        if shaded:
            guides = f"; shaded: the judgement's bands ({', '.join(shaded)})"
        if dashed:
            guides += f"; dashed: its time limits ({', '.join(dashed)})"
    limit = (
        f"; red dashed: the governor's pitch limit +-{math.degrees(theta_max_rad):.3g} deg"
        if theta_max_rad is not None
        else ""
    )
    plots = [
        (
            plot_depth(runs, out_dir / "depth.png", scenario, plan),
            f"Depth of the vehicle (SITL truth) per controller, the target (black) and each "
            f"governor's reference (thin dotted); depth axis down{guides}; a single step "
            f"gets a second panel zoomed to its target, where the bands are visible; {events}.",
        ),
        (
            plot_pitch(runs, out_dir / "pitch.png", scenario, theta_max_rad),
            f"Measured pitch and the governor's reference pitch, degrees, nose up +{limit}; "
            f"{events}.",
        ),
        (
            plot_elevator(runs, out_dir / "elevator.png", scenario, elevator_limit_rad),
            "Stern-plane command, degrees (+ = nose down), clamped at the limit"
            + ("" if elevator_limit_rad is None else " (red dashed)")
            + f"; {events}.",
        ),
    ]
    estimating = [r for r in runs if estimates(r)]
    if estimating:
        plots.append(
            (
                plot_estimation_error(estimating, out_dir / "estimation_error.png", scenario),
                "Error of the online estimate of [a1, a2, b], in % of the effective "
                "parameters (solid: the batch least-squares fit of the identifier's "
                "regression to each segment's data, start to the first event, the event to "
                "the end) and in % of the 3-state truth (dotted, discretised at the tick), "
                "for the controllers that estimate; shaded: +-5 % (the axis is linear to +-10 %, "
                "logarithmic beyond); the legend gives the "
                "time after each segment's start from which the error stays inside it "
                "('never': outside at the segment's end; the report text gives the "
                "effective values, b's standard error and the errors at each segment's "
                "end). The heave coupling and the fin lag keep the truth off what the "
                f"regression can reach; {events}.",
            )
        )
        memory = IdentifierConfig().memory_s
        ident_words = (
            " and the identification fit (`autopilot identify`, dashed) and its 95 % band "
            "(hatched), of the vehicle as identified, before any event changed it"
        )
        plots.append(
            (
                estimate_report.plot_estimate_band(
                    estimating, out_dir / "estimate_band.png", memory, scenario, fit_report
                ),
                "Fig. 5 with units: the online estimate of [a1, a2, b] (thick) against the "
                "batch least-squares fit of the identifier's regression over its own memory "
                f"window ({memory:g} s, the declared default; thin) and that fit's 95 % band "
                "(shaded)"
                + ("" if fit_report is None else ident_words)
                + ": where the estimate leaves the windowed band it is the identifier's "
                f"(prior, dead zone), not the data's; {events}.",
            )
        )
    plots.append(
        (
            plot_sliding(runs, out_dir / "sliding.png", scenario),
            f"Sliding variable s of the sliding-mode controllers (pid has none); {events}.",
        )
    )
    if any(authority_changed(r) for r in runs):
        plots.append(
            (
                plot_authority(runs, out_dir / "authority.png", scenario, plan),
                "Depth (SITL truth), pitch, stern-plane command and the authority monitor's "
                "health (flight record authority_health: ok / degraded / lost) on one time "
                "axis, with the judgement's detection limit (red dashed) on a fault scenario; "
                f"drawn when a monitor left ok; {events}.",
            )
        )
    return plots
