"""The hold controller with the manoeuvre's excitation added to its fin command.

The service flies this wrapper as its controller (``Service(controller_factory=...)``):
every failsafe, the envelope, the output clamp and the authority monitor stay the
service's own. The inner controller is stepped every tick as usual (it sees the applied
fin, excitation included, so its observers and identifier stay consistent), and the sum
is clamped to the elevator limit (always finite).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from autopilot.control.types import Controller, ControlStatus, Measurement
from autopilot.identify.manoeuvre import Manoeuvre


class ExcitedController:
    """``inner``'s command plus ``manoeuvre.excitation_rad``, clamped to ``limit_rad``."""

    def __init__(self, inner: Controller, manoeuvre: Manoeuvre, limit_rad: float) -> None:
        self.inner = inner
        self.manoeuvre = manoeuvre
        self.limit_rad = limit_rad
        self.name = inner.name
        self._out = 0.0
        self._trim: float | None = None

    @property
    def authority(self) -> Any:
        """The inner controller's authority monitor (the service reads ``controller.authority``)."""
        return getattr(self.inner, "authority", None)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, meas: Measurement, target_depth_m: float, dt_s: float) -> float:
        out = self.inner.step(meas, target_depth_m + self.manoeuvre.target_offset_m, dt_s)
        e = self.manoeuvre.excitation_rad
        if self.manoeuvre.open_loop:
            if self._trim is None:
                self._trim = self._out
            out = self._trim
        else:
            self._trim = None
        if not (math.isfinite(out) and math.isfinite(e)):
            return out  # the inner controller's own safe value, or non-finite: the service's
        self._out = max(-self.limit_rad, min(self.limit_rad, out + e))
        return self._out

    def status(self) -> ControlStatus:
        st = self.inner.status()
        return dataclasses.replace(st, elevator_cmd_rad=self._out)

    def reconfigure(self, cfg: Any) -> None:
        self.inner.reconfigure(cfg)
