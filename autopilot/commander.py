"""The tick's mode policy: which mode a tick flies in and what is said when it changes.

Pure (state + events -> mode and announcements; no I/O, no clock): the service feeds
it what the parts concluded this tick (the failsafe's verdict, the actuation watch, the
authority monitor, whether the command left) and sends what it returns. The modes are
the record's ``mode`` column (docs/service.md "Flight record"):

- ``off`` — not engaged: the elevator at trim (0 rad);
- ``control`` — the controller's command, inside the surface envelope;
- ``no_actuation`` — the fin does not act (command fate): held safe, or the law flies on
  while a contradicting echo is unbelieved;
- ``authority_lost`` — the authority monitor says the fin has no say: held safe;
- ``failsafe`` — no trustworthy measurement, target, controller output or link: safe.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

OFF = "off"
CONTROL = "control"
NO_ACTUATION = "no_actuation"
AUTHORITY_LOST = "authority_lost"
FAILSAFE = "failsafe"
# What the tick does before its command (plan): step the controller, or not.
STEP = "step"
HOLD_SAFE = "hold_safe"  # no_actuation: the safe position inside the envelope
# The modes in which a command that could not leave turns the tick into failsafe.
_FLYING = frozenset((CONTROL, AUTHORITY_LOST, NO_ACTUATION))


@dataclass(frozen=True)
class Announcement:
    """One STATUSTEXT (severity, text) and the log line that goes with it."""

    severity: int
    text: str
    level: str = "info"  # the log method: info, warning, error
    event: str = ""  # the log line's event ("" = no log line)
    fields: dict[str, Any] = field(default_factory=dict)


def plan(engaged: bool, control: bool, measured: bool, holds_safe: bool, targeted: bool) -> str:
    """What the tick does before its command: ``off``, ``hold_safe``, ``step`` or
    ``failsafe``. ``control`` is the failsafe's verdict, ``measured`` a measurement is
    there, ``holds_safe`` the actuation watch holds the fin safe, ``targeted`` a depth
    target is known."""
    if not engaged:
        return OFF
    if control and measured and holds_safe:
        return HOLD_SAFE
    if control and measured and targeted:
        return STEP
    return FAILSAFE


def stepped_mode(problem: str, actuation_active: bool) -> str:
    """The mode after a controller step: its output flies unless it had a ``problem``
    (then failsafe); a contradicting echo (actuation active, not holding safe) keeps
    ``no_actuation`` while the law flies on, unbelieved."""
    if problem:
        return FAILSAFE
    return NO_ACTUATION if actuation_active else CONTROL


def authority_mode(mode: str, lost: bool) -> str:
    """``control`` becomes ``authority_lost`` when the monitor says the fin does not act."""
    return AUTHORITY_LOST if mode == CONTROL and lost else mode


def sent_mode(mode: str, sent: bool) -> tuple[str, bool]:
    """The mode once the command went (or did not): a flying mode whose command never
    left is failsafe (the record must not say it flew). Returns (mode, forced): forced
    when the failsafe is to be forced to ``link_tx``."""
    if sent or mode not in _FLYING:
        return mode, False
    return FAILSAFE, True


def system_state(
    stopping: bool,
    engaged: bool,
    ticks: int,
    failsafe_code: str,
    mode: str,
    escalated: bool,
) -> int:
    """The truthful MAV_STATE for our HEARTBEAT."""
    if stopping:
        return mavlink.MAV_STATE_POWEROFF
    if not engaged:
        return mavlink.MAV_STATE_STANDBY
    if ticks == 0 or failsafe_code == "no_data" or failsafe_code.startswith("missing_"):
        return mavlink.MAV_STATE_BOOT
    if mode == FAILSAFE:
        return mavlink.MAV_STATE_CRITICAL
    if mode == NO_ACTUATION:  # the fin does not act; past critical_s: emergency
        return mavlink.MAV_STATE_EMERGENCY if escalated else mavlink.MAV_STATE_CRITICAL
    return mavlink.MAV_STATE_ACTIVE


def failsafe_announcement(kind: str, reason: str, code: str) -> Announcement:
    """A failsafe transition: ``resume`` (control back) or entering with ``reason``."""
    if kind == "resume":
        return Announcement(
            mavlink.MAV_SEVERITY_INFO, "Failsafe cleared: control resumed", "info",
            "failsafe cleared",
        )  # fmt: skip
    return Announcement(
        mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe: {reason}", "warning", "failsafe",
        {"reason": reason, "code": code},
    )  # fmt: skip


class Commander:
    """The announced state the mode policy remembers between ticks: the identifier's
    fallback and the speed source's use, each said once per change."""

    def __init__(self) -> None:
        self.fallback = False  # the identifier's estimates are not in use (as announced)
        self.speed_measured = False  # the speed source's readings are used (as announced)

    def identifier(self, fallback: bool, t_s: float) -> tuple[str, Announcement | None]:
        """The controller's status says ``fallback``: the record's ``identifier_change``
        (``fallback``, ``reengaged`` or "") and what is said on a change."""
        if fallback == self.fallback:
            return "", None
        self.fallback = fallback
        text = (
            "Identifier fallback: nominal model" if fallback else "Identifier estimates back in use"
        )
        say = Announcement(
            mavlink.MAV_SEVERITY_WARNING, text, "warning", "identifier",
            {"fallback": fallback, "t_s": t_s},
        )  # fmt: skip
        return ("fallback" if fallback else "reengaged"), say

    def speed(
        self, source: str, measured: bool, speed_mps: float, problem: str
    ) -> Announcement | None:
        """A speed source's reading became unusable for ``problem`` (the configured speed
        is used) or usable again: said once per change (never with ``source`` ``config``)."""
        if source == "config" or measured == self.speed_measured:
            return None
        self.speed_measured = measured
        if measured:
            text = f"Speed from {source}"
        else:
            text = f"Speed source lost: {problem}; configured {speed_mps:.2f} m/s"
        return Announcement(
            mavlink.MAV_SEVERITY_WARNING, text, "warning", "speed source",
            {"measured": measured, "source": source, "problem": problem},
        )  # fmt: skip


# The service's own events (each a STATUSTEXT and its log line, sent by Service._say).
def no_speed_source(speed_mps: float) -> Announcement:
    """Said once at start with ``speed_source: config``: the configured speed is flown."""
    return Announcement(
        mavlink.MAV_SEVERITY_NOTICE, f"No speed source: configured {speed_mps:.2f} m/s",
        "warning", "no speed source: the configured speed is used", {"speed_mps": speed_mps},
    )  # fmt: skip


def record_failing(error: str, opened: bool) -> Announcement:
    """The flight record cannot be opened (``opened`` False), or a write failed."""
    if not opened:
        return Announcement(
            mavlink.MAV_SEVERITY_ERROR, "Flight record failing: no record", "error",
            "flight record cannot be opened", {"error": error},
        )  # fmt: skip
    return Announcement(
        mavlink.MAV_SEVERITY_ERROR, "Flight record failing", "error",
        "flight record write failed", {"error": error},
    )  # fmt: skip


def stopping() -> Announcement:
    """On the way out, after the safe command."""
    return Announcement(mavlink.MAV_SEVERITY_NOTICE, "Autopilot stopping: elevator safe")


def heartbeat_lost() -> Announcement:
    return Announcement(
        mavlink.MAV_SEVERITY_WARNING, "Vehicle heartbeat lost", "warning", "vehicle heartbeat lost"
    )


def vehicle_restart(why: str) -> Announcement:
    return Announcement(
        mavlink.MAV_SEVERITY_WARNING, "Vehicle restart: rates requested", "warning",
        "vehicle restart", {"why": why},
    )  # fmt: skip


def period_mismatch(step_ms: int, period_ms: float) -> Announcement:
    """Lockstep: the vehicle's frame step is not the tick period."""
    return Announcement(
        mavlink.MAV_SEVERITY_WARNING, f"Frame step {step_ms}ms != tick {period_ms:g}ms",
        "warning", "lockstep period mismatch", {"frame_step_ms": step_ms, "tick_ms": period_ms},
    )  # fmt: skip
