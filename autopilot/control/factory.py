"""The controller factory: a controller by name, built from the control configuration.

The configuration modules import nothing from the controllers; this module sits above
both (config <- controllers <- factory), so there is no import circle.
"""

from __future__ import annotations

from autopilot.control.config import CONTROLLERS, ControlConfig
from autopilot.control.controllers import SlidingModeController
from autopilot.control.pid import CascadedPid
from autopilot.control.types import Controller


def make_controller(cfg: ControlConfig, name: str | None = None) -> Controller:
    """The controller ``name`` (default ``cfg.controller``) built from ``cfg``.

    Every one also has ``reconfigure(cfg)`` (live gains/limits, state kept).
    """
    which = cfg.controller if name is None else name
    if which == "asmc":
        return SlidingModeController(cfg, adaptive=True)
    if which == "smc":
        return SlidingModeController(cfg, adaptive=False)
    if which == "pid":
        return CascadedPid(cfg)
    raise ValueError(f"unknown controller {which!r}; choose one of {', '.join(CONTROLLERS)}")
