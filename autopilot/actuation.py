"""The service's mode when its commands do not take effect: ``no_actuation``.

:class:`autopilot.output.CommandFate` says each tick what became of the elevator commands;
this part turns a bad fate into the service's state and what the operator sees. The tick
is recorded ``no_actuation`` with the reason, the safe position is sent and the controller
is not stepped (its fin would not act), except when the servo echo contradicts the
commands: then the law's commands keep going out (:attr:`probing`), since the safe
position may be just where the servo is stuck. Entering is announced once (WARNING),
``actuation.critical_s`` without actuation escalates (CRITICAL, heartbeat EMERGENCY, and
the stern plane counts as lost for :class:`autopilot.authority_action.AuthorityAction`),
and a command that takes effect again is announced and flies ``control``. An output with no
evidence at all stays ``control`` and is said once after ``critical_s``. The texts and the
operator's view of each: docs/service.md "Command fate and no_actuation".
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from autopilot.config import ActuationConfig
from autopilot.control.authority import AuthorityStatus
from autopilot.link import mavlink
from autopilot.output import Fate


class ActuationWatch:
    """No-actuation state across ticks: entry, escalation and recovery, each said once."""

    def __init__(self, cfg: ActuationConfig, gcs: Any, log: Any) -> None:
        self.cfg = cfg
        self.gcs = gcs
        self.log = log
        self.stats: Counter[str] = Counter()
        self.fate = Fate("pending")
        self._last = self.fate  # the last fate other than not_sent (entry and recovery)
        self.since_s = math.nan  # tick time no_actuation began (NaN: commands act)
        self.escalated = False
        self._unconfirmed_s = math.nan  # tick time the fate became unconfirmed
        self._said_unconfirmed = False

    def reconfigure(self, cfg: ActuationConfig) -> None:
        self.cfg = cfg

    @property
    def probing(self) -> bool:
        """The servo echo contradicts the commands: the law's commands keep going out (not
        the safe position, which may be where the servo is stuck), so the echo following
        them again is seen."""
        return self.fate.fate == "contradicted"

    @staticmethod
    def _bad(fate: Fate) -> bool:
        """A fate that makes the tick ``no_actuation``: ``not_sent`` is the failsafe's (the
        link cannot send: recorded ``failsafe``, ``cannot send: ...``, announced there)."""
        return not fate.ok and fate.fate != "not_sent"

    @property
    def active(self) -> bool:
        """The commands do not take effect (this tick is ``no_actuation``)."""
        return self._bad(self.fate)

    @property
    def holds_safe(self) -> bool:
        """No actuation, and the safe position is what to send (not :attr:`probing`)."""
        return self.active and not self.probing

    def update(self, fate: Fate, t_s: float) -> bool:
        """This tick's fate at tick time ``t_s``; True when actuation just came back (the
        caller resets the controller)."""
        self.fate = fate
        self.stats[f"fate_{fate.fate}"] += 1
        self._unconfirmed(fate, t_s)
        if fate.fate == "not_sent":  # the failsafe's: the no_actuation state stays as it was
            return False
        old, self._last = self._last, fate
        if self._bad(fate):
            if not self._bad(old):
                self.since_s = t_s
                self.stats["no_actuation"] += 1
                self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"No actuation: {fate.reason}")
                self.log.warning("no actuation", fate=fate.fate, reason=fate.reason)
            elif fate.fate != old.fate:
                self.log.warning("no actuation", fate=fate.fate, reason=fate.reason)
            held = t_s - self.since_s
            if not self.escalated and held + 1e-9 >= self.cfg.critical_s:
                self.escalated = True
                self.stats["no_actuation_critical"] += 1
                self.gcs.statustext(
                    mavlink.MAV_SEVERITY_CRITICAL, f"No actuation for {held:.1f}s: {fate.reason}"
                )
                self.log.error("no actuation: critical", held_s=held, reason=fate.reason)
            return False
        if not self._bad(old):
            return False
        held = t_s - self.since_s
        self.since_s, self.escalated = math.nan, False
        self.stats["actuation_back"] += 1
        self.gcs.statustext(
            mavlink.MAV_SEVERITY_NOTICE,
            f"Actuation back: commands {fate.fate} (none for {held:.1f}s)",
        )
        self.log.warning("actuation back", fate=fate.fate, after_s=held)
        return True

    def _unconfirmed(self, fate: Fate, t_s: float) -> None:
        """Say once that nothing confirms the commands (after ``critical_s`` of it)."""
        if fate.fate != "unconfirmed":
            self._unconfirmed_s = math.nan
            if fate.fate == "echoed":  # evidence came: a later loss of it is said again
                self._said_unconfirmed = False
            return
        if math.isnan(self._unconfirmed_s):
            self._unconfirmed_s = t_s
        held = t_s - self._unconfirmed_s
        if not self._said_unconfirmed and held + 1e-9 >= self.cfg.critical_s:
            self._said_unconfirmed = True
            self.stats["unconfirmed_said"] += 1
            self.gcs.statustext(mavlink.MAV_SEVERITY_NOTICE, f"Commands unconfirmed: {fate.reason}")
            self.log.warning("commands unconfirmed", reason=fate.reason, held_s=held)

    def authority_status(self, monitor: AuthorityStatus) -> AuthorityStatus:
        """The verdict the authority action acts on: the monitor's, or ``lost`` once the
        commands have not taken effect for ``critical_s``."""
        if not self.escalated:
            return monitor
        return AuthorityStatus(
            health="lost",
            reason=f"no actuation ({self.fate.reason})",
            response_effectiveness=monitor.response_effectiveness,
            response_std=monitor.response_std,
            identified_effectiveness=monitor.identified_effectiveness,
            time_s=monitor.time_s,
        )
