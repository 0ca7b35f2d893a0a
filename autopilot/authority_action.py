"""The service's action on the stern-plane authority monitor's verdict.

The monitor (:mod:`autopilot.control.authority`) is pure and lives in the depth controller
as ``controller.authority``; this part reads its status every tick and does the I/O the
verdict calls for: each change of health announced once (CRITICAL for ``lost``, NOTICE for
``degraded``, INFO back to ``ok``) and logged; the health and the effectiveness estimate
published (NAMED_VALUE_FLOAT ``auth``, ``auth_eff``) and recorded; the safe elevator after
``lost`` (:attr:`AuthorityAction.lost`); and with ``authority.action: surface`` the
flight controller's SURFACE mode asked for (``MAV_CMD_DO_SET_MODE``), confirmed from its
HEARTBEAT and asked again every ``retry_s`` up to ``attempts`` times. A controller without a
monitor (the PID baseline) reads as health ``ok`` with a NaN effectiveness: there is no
per-controller case here. The choices and their reasons: docs/service.md "Loss of
stern-plane authority".
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from autopilot.control.authority import HEALTH_STATES, AuthorityStatus
from autopilot.link import mavlink
from auv_common.settings import param

SEVERITY = {
    "lost": mavlink.MAV_SEVERITY_CRITICAL,
    "no_authority": mavlink.MAV_SEVERITY_WARNING,
    "degraded": mavlink.MAV_SEVERITY_NOTICE,
    "ok": mavlink.MAV_SEVERITY_INFO,
}
NO_MONITOR = AuthorityStatus()  # what a controller without a monitor reads as


def monitor_status(controller: Any) -> AuthorityStatus:
    """The authority verdict of ``controller`` (``controller.authority``), ok/NaN without one."""
    monitor = getattr(controller, "authority", None)
    return monitor.status() if monitor is not None else NO_MONITOR


def health_code(health: str) -> int:
    """0 ok, 1 degraded, 2 lost, 3 no authority at this speed (the record's and
    NAMED_VALUE_FLOAT's number)."""
    return HEALTH_STATES.index(health)


@dataclass(frozen=True)
class AuthorityActionConfig:
    """What the service does when the stern-plane authority monitor changes its verdict
    (the monitor itself is ``control.authority``; docs/service.md "Loss of stern-plane
    authority")."""

    action: str = param(
        "alert",
        mavlink="ACTION",
        choices=("alert", "surface"),
        doc="on lost: alert = STATUSTEXT CRITICAL only; surface = also ask the flight "
        "controller for its SURFACE mode (MAV_CMD_DO_SET_MODE) and confirm it from the "
        "vehicle HEARTBEAT's custom_mode (the elevator goes to its safe position either way)",
        live=True,
    )
    surface_mode: int = param(
        9, lo=0, hi=255, doc="ArduSub custom mode number of SURFACE (HEARTBEAT custom_mode)"
    )
    retry_s: float = param(
        2.0,
        mavlink="RETRY",
        lo=0.1,
        hi=60.0,
        unit="s",
        doc="surface: DO_SET_MODE is sent again when the heartbeat has not confirmed the mode "
        "this long after the last one (the vehicle heartbeat comes at 1 Hz)",
        live=True,
    )
    attempts: int = param(
        3,
        mavlink="ATTEMPTS",
        lo=1,
        hi=20,
        doc="surface: DO_SET_MODE is sent at most this many times; unconfirmed after the "
        "last one's retry_s: log + STATUSTEXT CRITICAL",
        live=True,
    )


class AuthorityAction:
    """Announce authority changes once each; on ``lost`` with ``surface``, get SURFACE mode."""

    def __init__(
        self, cfg: AuthorityActionConfig, gcs: Any, link: Any, vehicle: tuple[int, int], log: Any
    ) -> None:
        self.cfg = cfg
        self.gcs = gcs
        self.link = link
        self.vehicle = vehicle
        self.log = log
        self.stats: Counter[str] = Counter()
        self.status: AuthorityStatus = NO_MONITOR
        self.vehicle_mode: int | None = None  # the vehicle HEARTBEAT's custom_mode
        self._reset_surface()

    def _reset_surface(self) -> None:
        self.surface_sent = 0  # DO_SET_MODE commands sent for this loss
        self.surface_first_s = math.nan  # when the first one left (tick time)
        self._surface_last_s = math.nan
        self.surface_state = ""  # "" | requested | confirmed | not_confirmed

    def reconfigure(self, cfg: AuthorityActionConfig) -> None:
        self.cfg = cfg

    @property
    def lost(self) -> bool:
        """The stern plane is declared lost, or has no authority at this speed: the elevator
        goes to its safe position (a fin held at its stop for minutes does nothing but
        harm). Only a loss asks for the SURFACE mode."""
        return self.status.health in ("lost", "no_authority")

    def values(self) -> tuple[int, float]:
        """``(health code, response effectiveness)`` for the record and the GCS (the
        estimate to 4 decimals: its std is 0.05 or more, and the record row stays short)."""
        eff = self.status.response_effectiveness
        return health_code(self.status.health), round(eff, 4) if math.isfinite(eff) else eff

    # ------------------------------------------------------------------ inputs
    def on_heartbeat(self, msg: Any) -> None:
        self.vehicle_mode = int(msg.custom_mode)

    def on_ack(self, msg: Any) -> bool:
        """A COMMAND_ACK from the vehicle; True if it answered our DO_SET_MODE."""
        if msg.command != mavlink.MAV_CMD_DO_SET_MODE:
            return False
        ok = msg.result == mavlink.MAV_RESULT_ACCEPTED
        self.stats["set_mode_ack_ok" if ok else "set_mode_ack_refused"] += 1
        if not ok:
            self.log.warning("DO_SET_MODE refused by the vehicle", result=int(msg.result))
        return True

    # ------------------------------------------------------------------ the tick
    def update(self, status: AuthorityStatus, t_s: float) -> None:
        """This tick's verdict (the controller's, or :data:`NO_MONITOR`) at tick time ``t_s``."""
        old = self.status
        self.status = status
        if status.health != old.health:
            self._announce(old.health, status)
            if old.health == "lost" and status.health != "lost":
                self._reset_surface()  # a reset monitor: a later loss surfaces again
        if status.health == "lost" and self.cfg.action == "surface":
            self._surface(t_s)

    def _announce(self, old: str, st: AuthorityStatus) -> None:
        self.stats[f"authority_{st.health}"] += 1
        if st.health == "ok":
            text = f"Authority ok (was {old})"
        elif st.health == "lost":
            text = f"Authority lost: {st.reason}; elevator safe"
        elif st.health == "no_authority":
            text = f"No fin authority: {st.reason}; elevator safe"
        else:
            text = f"Authority degraded: {st.reason}"
        self.gcs.statustext(SEVERITY[st.health], text)
        log = self.log.error if st.health == "lost" else self.log.info
        log(
            "authority",
            health=st.health,
            was=old,
            reason=st.reason,
            effectiveness=st.response_effectiveness,
            identified=st.identified_effectiveness,
        )

    def _surface(self, t_s: float) -> None:
        cfg = self.cfg
        if self.surface_state in ("confirmed", "not_confirmed"):
            return
        if self.surface_state == "requested" and self.vehicle_mode == cfg.surface_mode:
            self.surface_state = "confirmed"
            took = t_s - self.surface_first_s
            self.stats["surface_confirmed"] += 1
            self.gcs.statustext(
                mavlink.MAV_SEVERITY_NOTICE,
                f"SURFACE mode confirmed {took:.1f}s after request ({self.surface_sent} sent)",
            )
            self.log.warning("surface mode confirmed", after_s=took, sent=self.surface_sent)
            return
        if self.surface_sent and t_s - self._surface_last_s < cfg.retry_s:
            return
        if self.surface_sent >= cfg.attempts:
            self.surface_state = "not_confirmed"
            self.stats["surface_not_confirmed"] += 1
            self.gcs.statustext(
                mavlink.MAV_SEVERITY_CRITICAL,
                f"SURFACE mode NOT confirmed after {self.surface_sent} requests "
                f"(vehicle mode {self.vehicle_mode})",
            )
            self.log.error(
                "surface mode not confirmed", sent=self.surface_sent, mode=self.vehicle_mode
            )
            return
        self.link.send(
            mavlink.MAVLink_command_long_message(
                self.vehicle[0], self.vehicle[1], mavlink.MAV_CMD_DO_SET_MODE, 0,
                float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(cfg.surface_mode),
                0.0, 0.0, 0.0, 0.0, 0.0,
            )
        )  # fmt: skip
        self.surface_sent += 1
        self.stats["set_mode_sent"] += 1
        self._surface_last_s = t_s
        if self.surface_state == "":
            self.surface_state = "requested"
            self.surface_first_s = t_s
        self.log.warning("surface mode requested", attempt=self.surface_sent, mode=cfg.surface_mode)
