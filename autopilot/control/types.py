"""The contract between the control core and whatever feeds it (service, in-process loop)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from autopilot.control.config import ControlConfig

NAN = math.nan


@dataclass(frozen=True)
class Measurement:
    """One validated sample of the vehicle's vertical-plane state, handed to a controller.

    ``elevator_applied_rad`` is the stern-plane angle actually applied over the last
    period (servo feedback where the vehicle reports it, else the last command after
    clamping): the identifier must regress on what the plant received.

    ``speed_mps`` is the current forward speed (a speed source such as VFR_HUD, or the
    service's configured speed); ``None`` means there is no speed source and the model
    uses ``vehicle.nominal_speed_mps``. A non-finite value is a bad sample, like any
    other field (safe output).
    """

    depth_m: float
    pitch_rad: float
    pitch_rate_radps: float
    elevator_applied_rad: float
    speed_mps: float | None = None


@dataclass(frozen=True)
class ControlStatus:
    """Snapshot of a controller's internals after a step, for logs, records and telemetry.

    Fields that do not apply to a controller are NaN (or False).
    """

    controller: str
    elevator_cmd_rad: float
    ref_depth_m: float = NAN
    ref_pitch_rad: float = NAN
    ref_pitch_rate_radps: float = NAN
    s: float = NAN
    a1: float = NAN
    a2: float = NAN
    b: float = NAN
    pred_error: float = NAN
    integral: float = NAN
    saturated: bool = False
    switching_saturated: bool = False
    estimator_frozen: bool = False
    fallback: bool = False
    law_scale: float = NAN  # the law's B1 over the nominal model's at this speed
    drift_mps: float = NAN  # depth observer's vertical drift w_b (current, sink), + down
    safe: bool = False  # the output is the safe position (non-finite input or result)


class Controller(Protocol):
    """A depth controller: pure, stepped once per tick by its runner."""

    name: str

    def reset(self) -> None:
        """Forget all internal state (integrators, estimates, reference) as at start."""

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        """Elevator command (rad, clamped, always finite) for this tick."""

    def status(self) -> ControlStatus:
        """Internals after the last step."""

    def reconfigure(self, cfg: ControlConfig) -> None:
        """Apply new gains and limits live (a GCS PARAM_SET), keeping estimator state."""


def finite_inputs(meas: Measurement, target_depth_m: float, dt_s: float) -> bool:
    """Every input of a step is finite (and the period positive); else the step is a safe one."""
    isf = math.isfinite
    return (
        isf(meas.depth_m)
        and isf(meas.pitch_rad)
        and isf(meas.pitch_rate_radps)
        and isf(meas.elevator_applied_rad)
        and (meas.speed_mps is None or isf(meas.speed_mps))
        and isf(target_depth_m)
        and isf(dt_s)
        and dt_s > 0.0
    )


def clamp(x: float, lim: float) -> float:
    """``x`` clamped to ``[-lim, lim]``."""
    return lim if x > lim else (-lim if x < -lim else x)
