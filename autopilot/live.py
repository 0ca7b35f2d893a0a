"""What a ground station changes in flight: the configuration's live settings, the
engaged controller and the depth target.

One path per change: the GCS handler decodes and bound-checks a PARAM_SET or a position
target and hands it here; the change is checked like the file, applied to every part
that has live settings, and the error text (or None) goes straight back as the answer.
The two parameters that are actions rather than settings (``AP_TARGET_M``, the depth
target; ``AP_CONTROLLER``, the controller choice) have their handler here too; no other
key is special-cased.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from autopilot import config as config_mod
from autopilot.config import ServiceConfig
from autopilot.control.types import Controller
from autopilot.gcs import KEY_CONTROLLER, KEY_TARGET, ParamDef
from autopilot.link import mavlink
from auv_common.settings import ConfigError, get_path, replace_path

ControllerFactory = Callable[[Any, str], Controller]


class LiveSettings:
    """The owner of the live configuration, the controller and the depth target.

    ``attach`` hands it the parts built after it: the GCS side (announcements, the target
    echo, the parameter table), the failsafe (the surface envelope a target is held at)
    and the other parts with live settings; each gets its own section of a new
    configuration (:meth:`reconfigure`)."""

    def __init__(self, cfg: ServiceConfig, factory: ControllerFactory, log: Any) -> None:
        self.cfg = cfg
        self.factory = factory
        self.log = log
        self.t0 = time.monotonic()  # the service's start (time_boot_ms of what it sends)
        self.engaged = cfg.engaged
        self.controller: Controller = factory(cfg.control, cfg.control.controller)
        self.target_depth_m: float | None = cfg.target_depth_m
        self.gcs: Any = None
        self.failsafe: Any = None
        self.output: Any = None
        self.authority: Any = None
        self.actuation: Sequence[Any] = ()  # the command fate and the actuation watch
        self._actions: dict[str, Callable[[Any], str | None]] = {
            KEY_TARGET: self._target_param,
            KEY_CONTROLLER: lambda value: self._select_controller(str(value)),
        }

    def attach(
        self, gcs: Any, failsafe: Any, output: Any, authority: Any, actuation: Sequence[Any]
    ) -> None:
        """The parts built after this one: where changes are said and applied."""
        self.gcs, self.failsafe, self.output = gcs, failsafe, output
        self.authority, self.actuation = authority, actuation

    @property
    def controller_name(self) -> str:
        return self.cfg.control.controller if self.engaged else "off"

    def state(self) -> tuple[ServiceConfig, bool, float]:
        """What the parameter table publishes: the configuration, engaged, the target."""
        return self.cfg, self.engaged, self.target_or_nan()

    # ----------------------------------------------------------------- params
    def param_set(self, d: ParamDef, value: Any) -> str | None:
        """Apply one PARAM_SET (already decoded and bound-checked); an error text refuses it.

        Every parameter but the two actions is a live setting: the new configuration is
        built and checked like the file, then handed to every part (:meth:`reconfigure`)."""
        action = self._actions.get(d.key)
        if action is not None:
            return action(value)
        if d.index is not None:
            items = list(get_path(self.cfg, d.key))  # tuples are set item by item
            if d.index >= len(items):
                return f"{d.key} has only {len(items)} items"
            items[d.index] = value
            value = tuple(items)
        try:
            new = replace_path(self.cfg, d.key, value, source="PARAM_SET")
        except ConfigError as exc:
            return "; ".join(f"{p.key}: {p.message}" for p in exc.problems)
        problems = config_mod.check(new, "PARAM_SET")
        if problems:
            return "; ".join(f"{p.key}: {p.message}" for p in problems)
        try:
            self.reconfigure(new)
        except ValueError as exc:
            return str(exc)
        self.log.info("parameter set", name=d.name, key=d.key, value=value)
        return None

    def reconfigure(self, new: ServiceConfig) -> None:
        """Hand each part that has live settings its section of a new configuration (the
        GCS side has none: it publishes what :meth:`state` says). The controller goes
        first: it may refuse (ValueError), and then nothing has changed."""
        self.controller.reconfigure(new.control)
        self.failsafe.reconfigure(new.failsafe, new.telemetry, new.control.vehicle.min_speed_mps)
        self.output.reconfigure(new.control.law.elevator_limit_rad)
        self.authority.reconfigure(new.authority)
        for part in self.actuation:
            part.reconfigure(new.actuation)
        self.cfg = new

    def _select_controller(self, name: str) -> str | None:
        if name == "off":
            if self.engaged:
                self.engaged = False
                self.gcs.statustext(mavlink.MAV_SEVERITY_NOTICE, "Controller off: elevator trim")
            return None
        if name != self.cfg.control.controller or not self.engaged:
            try:
                new = dataclasses.replace(
                    self.cfg, control=dataclasses.replace(self.cfg.control, controller=name)
                )
                controller = self.factory(new.control, name)
            except (ValueError, ConfigError) as exc:
                return str(exc)
            self.cfg, self.controller, self.engaged = new, controller, True
            self.gcs.statustext(mavlink.MAV_SEVERITY_NOTICE, f"Controller {name} engaged")
            self.log.info("controller", name=name)
        return None

    # ---------------------------------------------------------------- targets
    def target_or_nan(self) -> float:
        return math.nan if self.target_depth_m is None else self.target_depth_m

    def check_target(self, depth_m: float) -> str | None:
        """Why ``depth_m`` cannot be a target (None: it can)."""
        g = self.cfg.gcs
        if not math.isfinite(depth_m):
            return f"{depth_m} is not finite"
        if not g.target_min_m <= depth_m <= g.target_max_m:
            return f"{depth_m:g}m outside [{g.target_min_m:g}, {g.target_max_m:g}]m"
        return None

    def target(self, depth_m: float, source: str) -> str | None:
        """A depth target from a ground station (SET_POSITION_TARGET_*): adopted, or why not."""
        error = self.check_target(depth_m)
        if error is None:
            self.adopt_target(depth_m, source)
        return error

    def hold(self, depth_m: float) -> None:
        """No target yet: hold the first valid depth (within the target range)."""
        g = self.cfg.gcs
        self.adopt_target(min(g.target_max_m, max(g.target_min_m, depth_m)), "hold")

    def adopt_target(self, depth_m: float, source: str) -> None:
        self.target_depth_m = depth_m
        ms = int((time.monotonic() - self.t0) * 1000)
        self.gcs.position_target(ms, depth_m)
        text = f"Depth target {depth_m:.2f} m ({source})"
        held = self.failsafe.held_target(depth_m)
        if held is not None:
            text += f", held at {held:.2f} m (surface envelope)"
        self.gcs.statustext(mavlink.MAV_SEVERITY_INFO, text)
        self.log.info("depth target", depth_m=depth_m, source=source)

    def _target_param(self, value: Any) -> str | None:
        return self.target(float(value), "param")
