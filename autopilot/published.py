"""What the service publishes of each tick: the flight-record row and the NAMED_VALUE_FLOAT
internals (docs/service.md "Flight record", "NAMED_VALUE_FLOAT and STATUSTEXT").

Pure builders: the tick hands them what it used and decided; the record's writer
(:mod:`autopilot.record`) and the GCS side (:mod:`autopilot.gcs`) send them.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

from autopilot.telemetry import valid_value

if TYPE_CHECKING:
    from autopilot.clock import Tick
    from autopilot.control.types import ControlStatus, Measurement
    from autopilot.telemetry import Telemetry

# The controller status published every tick: (ControlStatus field = record column,
# NAMED_VALUE_FLOAT name, at most 10 characters). NaN where there is no status yet.
STATUS_FIELDS = (
    ("ref_depth_m", "ref_depth"), ("ref_pitch_rad", "ref_pitch"), ("s", "s"), ("a1", "a1"),
    ("a2", "a2"), ("b", "b"), ("pred_error", "pred_err"), ("law_scale", "law_scale"),
    ("drift_mps", "drift"),
)  # fmt: skip


def status_values(st: ControlStatus | None) -> dict[str, float]:
    """The :data:`STATUS_FIELDS` of ``st`` by record column (NaN without a status)."""
    return {f: (getattr(st, f) if st is not None else math.nan) for f, _ in STATUS_FIELDS}


def tick_row(
    tick: Tick,
    tel: Telemetry,
    meas: Measurement | None,
    cmd_rad: float,
    status: ControlStatus | None,
    *,
    target_m: float,
    controller: str,
    mode: str,
    reason: str,
    authority: tuple[float, float],
    rejected: int,
    fate: str,
) -> dict[str, Any]:
    """One tick's row (the fields of the module docstring, in order): the measurement the
    tick used, else the telemetry's latest valid values; ``identifier_change`` (the tick
    the identifier's health changes) and ``input_event`` are set by the caller."""
    return {
        "t_s": tick.t_s,
        "vehicle_time_s": tel.vehicle_ms / 1000.0 if tel.vehicle_ms is not None else math.nan,
        "depth_m": meas.depth_m if meas else valid_value(tel.depth),
        "pitch_rad": meas.pitch_rad if meas else valid_value(tel.pitch),
        "pitch_rate_radps": meas.pitch_rate_radps if meas else valid_value(tel.pitch_rate),
        "target_depth_m": target_m,
        "elevator_cmd_rad": cmd_rad,
        "elevator_applied_rad": meas.elevator_applied_rad if meas else valid_value(tel.elevator),
        **status_values(status),
        "controller": controller,
        "mode": mode,
        "failsafe_reason": reason,
        "lateness_s": tick.lateness_s,
        "fallback": bool(status.fallback) if status else False,
        "identifier_change": "",
        "speed_mps": meas.speed_mps if meas and meas.speed_mps is not None else math.nan,
        "authority_health": authority[0],
        "authority_effectiveness": authority[1],
        "missed": tick.missed,
        "rejected": rejected,
        "command_fate": fate,
        "input_event": "",
    }


def state_values(*, failsafe: bool, no_act: float, fallback: bool) -> dict[str, float]:
    """The NAMED_VALUE_FLOAT state values: failsafe and fallback 0/1, ``no_act`` 0 (acting),
    1 (no actuation), 2 (past its critical time). Published with the internals and, by the
    service, the tick one of them changes (a state shorter than a status period is seen)."""
    return {
        "failsafe": 1.0 if failsafe else 0.0,
        "no_act": no_act,
        "fallback": 1.0 if fallback else 0.0,
    }


class StateValues:
    """The state values (:func:`state_values`) as last published: :meth:`publish` sends
    the ones that changed, the tick they change, so a ground station sees a state shorter
    than a status period (a lockstep run passes a 3 s no-actuation in a few wall-clock
    milliseconds); the status task publishes all of them at its rate besides."""

    def __init__(self) -> None:
        self.last: dict[str, float] = {}

    @staticmethod
    def no_act(actuation: Any) -> float:
        """``no_act`` of an :class:`autopilot.actuation.ActuationWatch`: 0, 1 or 2."""
        return float(actuation.active) + float(actuation.escalated)

    def publish(
        self, gcs: Any, t0_s: float, failsafe: bool, actuation: Any, fallback: bool
    ) -> None:
        """Send (``gcs.named_values``) the values that differ from the last published."""
        now = state_values(failsafe=failsafe, no_act=self.no_act(actuation), fallback=fallback)
        changed = {k: v for k, v in now.items() if self.last.get(k) != v}
        if changed:
            self.last.update(changed)
            gcs.named_values(int((time.monotonic() - t0_s) * 1000), changed)


def internals(
    tel: Any,
    status: Any,
    *,
    elev_cmd: float,
    target: float,
    failsafe: bool,
    no_act: float,
    fallback: bool,
    rejected: int,
    authority: tuple[float, float],
) -> dict[str, float]:
    """The NAMED_VALUE_FLOAT internals (names of at most 10 characters): the latest valid
    depth and pitch, the controller status (:data:`autopilot.record.STATUS_FIELDS`), the
    last command and target, the failsafe / no_actuation / fallback flags, the rejections
    and the authority monitor's health and effectiveness."""
    st = status_values(status)
    return {
        "depth": valid_value(tel.depth),
        "pitch": valid_value(tel.pitch),
        **{name: st[f] for f, name in STATUS_FIELDS},
        "elev_cmd": elev_cmd,
        "target": target,
        **state_values(failsafe=failsafe, no_act=no_act, fallback=fallback),
        "rejected": float(rejected),
        **dict(zip(("auth", "auth_eff"), map(float, authority), strict=True)),
    }
