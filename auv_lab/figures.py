"""What every lab figure shares: one run's data (:class:`RunData`), one colour and line
style per controller, the disturbance-event markers, titles naming the scenario, and the
one place a figure is laid out, written and closed.

Each controller has its own colour *and* line style (asmc solid blue, smc dashed orange,
pid dash-dot green), so the two sliding-mode controllers, which fly almost alike, stay
apart in print and for colour-blind readers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

COLORS = {"asmc": "tab:blue", "smc": "tab:orange", "pid": "tab:green"}
LINESTYLES = {"asmc": "-", "smc": "--", "pid": "-."}


@dataclass(frozen=True)
class RunData:
    """One controller's run: flight-record columns and ground-truth columns on the tick times."""

    controller: str
    record: Mapping[str, np.ndarray]
    truth_depth_m: np.ndarray
    true_params: np.ndarray  # shape (n, 3): the paper's [a1, a2, b] of the true 3-state model
    event_times_s: tuple[float, ...] = field(default=())  # disturbance events, for the plots


def controller_color(name: str) -> str:
    """One colour per controller in every plot (the experiment's and the campaign's)."""
    return COLORS.get(name, "tab:gray")


def linestyle(name: str) -> str:
    """One line style per controller in every plot."""
    return LINESTYLES.get(name, ":")


def mark_events(ax: plt.Axes, runs: Sequence[RunData]) -> None:
    """A dotted vertical line at each disturbance event after the step, labelled once."""
    times = sorted({t for run in runs for t in run.event_times_s if t > 0.0})
    for i, t in enumerate(times):
        ax.axvline(t, color="k", ls=":", lw=1.0, alpha=0.7, label="events" if i == 0 else None)


def save_figure(fig: plt.Figure, path: Path) -> Path:
    """Lay out, write and close a figure (every report plot ends here)."""
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def scenario_title(what: str, scenario: str, figure: str = "") -> str:
    """A plot title naming the scenario (the paper's figure number on the paper's own)."""
    title = f"{scenario}: {what}" if scenario else what
    return title + (f" (the paper's {figure})" if figure and scenario == "paper" else "")
