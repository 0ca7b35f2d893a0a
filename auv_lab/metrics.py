"""The metrics of design §7: one implementation for tests, benchmarks and the report.

Input: per-tick numpy arrays keyed by the flight-record column names of
docs/contracts.md section 5 (``t_s``, ``depth_m``, ``target_depth_m``, ``pitch_rad``,
``elevator_cmd_rad``, ``pred_error``; NaN where a value is missing), plus the times
of the scenario's events. It works the same on an in-process loop
(``auv_lab.closed_loop``) and on a service flight record (JSON Lines, ``null`` -> NaN).

The step is the first tick with a finite target; the *step window* runs from there to
the first event after it (or the end). Settling, overshoot and the steady RMS before the
event are measured in that window; recovery after the disturbance (default: the first
event after the step) and the final steady RMS to the end of the record. Each
definition: design §7 and :func:`compute_metrics`; NaN where a metric is never reached.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Metrics:
    """design §7 figures for one run (NaN where undefined)."""

    step_time_s: float
    step_size_m: float
    settling_time_s: float
    overshoot_m: float
    steady_rms_before_m: float
    steady_rms_final_m: float
    iae_m_s: float
    recovery_time_s: float
    elevator_tv_radps: float
    peak_elevator_rad: float
    peak_pitch_rad: float
    pred_error_rms: float

    def as_dict(self) -> dict[str, float]:
        """Plain ``{name: value}`` (for JSON, tables and reports)."""
        return dataclasses.asdict(self)


def _col(rec: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    return np.asarray(rec[key], dtype=float)


def _stays_within(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time after which ``|err| <= band`` holds to the last sample (NaN if never)."""
    if t.size == 0:
        return math.nan
    outside = ~(np.abs(err) <= band)  # NaN counts as outside
    if not outside.any():
        return float(t[0])
    last_out = int(np.flatnonzero(outside)[-1])
    if last_out == t.size - 1:
        return math.nan
    return float(t[last_out + 1])


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def compute_metrics(
    rec: Mapping[str, np.ndarray],
    event_times_s: Sequence[float] = (),
    *,
    depth_key: str = "depth_m",
    disturbance_time_s: float | None = None,
    settle_fraction: float = 0.05,
    steady_window_s: float = 3.0,
    recovery_band_m: float = 0.1,
) -> Metrics:
    """Every design §7 metric of one record (see the module docstring)."""
    t = _col(rec, "t_s")
    z = _col(rec, depth_key)
    target = _col(rec, "target_depth_m")
    nan = math.nan
    has_target = np.flatnonzero(np.isfinite(target))
    if t.size < 2 or has_target.size == 0:
        return Metrics(*([nan] * 12))
    i0 = int(has_target[0])
    t_step = float(t[i0])
    z_to = float(target[i0])
    # the depth the step starts from: the first measured one at or after it (a record may
    # begin with ticks without a depth, e.g. the service waiting for its depth reference)
    measured = np.flatnonzero(np.isfinite(z[i0:]))
    z_from = float(z[i0 + measured[0]]) if measured.size else nan
    size = z_to - z_from
    later = sorted(e for e in event_times_s if e > t_step + 1e-9)
    t_event = later[0] if later else math.inf
    t_end = float(t[-1])

    err = z - target
    win = (t >= t_step) & (t < t_event)
    settle_abs = _stays_within(t[win], err[win], settle_fraction * abs(size))
    settling = settle_abs - t_step if math.isfinite(settle_abs) else nan

    direction = 1.0 if size >= 0.0 else -1.0
    excess = direction * err[win]
    excess = excess[np.isfinite(excess)]
    overshoot = max(0.0, float(excess.max())) if excess.size else nan

    def steady_before(t_stop: float) -> float:
        sel = (t >= t_stop - steady_window_s) & (t < t_stop) & (t >= t_step)
        return _rms(err[sel]) if sel.any() else nan

    before = steady_before(t_event) if math.isfinite(t_event) else nan
    final = steady_before(t_end + 1e-9)

    after = t >= t_step
    dt = np.diff(t[after])
    ae = np.abs(err[after])
    ae = np.where(np.isfinite(ae), ae, 0.0)
    iae = float(np.sum(0.5 * (ae[1:] + ae[:-1]) * dt)) if dt.size else nan

    t_dist = disturbance_time_s if disturbance_time_s is not None else t_event
    if math.isfinite(t_dist):
        sel = t >= t_dist
        rec_abs = _stays_within(t[sel], err[sel], recovery_band_m)
        recovery = rec_abs - t_dist if math.isfinite(rec_abs) else nan
    else:
        recovery = nan

    u = _col(rec, "elevator_cmd_rad")
    du = np.abs(np.diff(u))
    du = du[np.isfinite(du)]
    duration = t_end - float(t[0])
    tv = float(du.sum() / duration) if duration > 0 else nan
    uf = u[np.isfinite(u)]
    peak_u = float(np.abs(uf).max()) if uf.size else nan
    th = _col(rec, "pitch_rad")
    thf = th[np.isfinite(th)]
    peak_th = float(np.abs(thf).max()) if thf.size else nan
    pe = _rms(_col(rec, "pred_error")) if "pred_error" in rec else nan

    return Metrics(
        step_time_s=t_step,
        step_size_m=size,
        settling_time_s=settling,
        overshoot_m=overshoot,
        steady_rms_before_m=before,
        steady_rms_final_m=final,
        iae_m_s=iae,
        recovery_time_s=recovery,
        elevator_tv_radps=tv,
        peak_elevator_rad=peak_u,
        peak_pitch_rad=peak_th,
        pred_error_rms=pe,
    )
