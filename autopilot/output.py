"""Elevator output: the three command forms of design §6.2 behind one small interface.

:class:`ServoOutput` (``MAV_CMD_DO_SET_SERVO``: ArduPilot holds the last value with no
timeout, so the service owns the failsafe), :class:`RcOverrideOutput`
(``RC_CHANNELS_OVERRIDE`` on one channel, sent as the GCS system id, the only one ArduSub
obeys) and :class:`ActuatorOutput` (``MAV_CMD_DO_SET_ACTUATOR``, PX4, normalized -1..1).
Every form clamps to the stern-plane limit and maps through the configured
:class:`~auv_common.pwm.PwmMap`; a non-finite angle is refused with a ValueError (the last
line of defence: the tick replaces it with the safe position before it gets here).
:class:`CommandFate` says each tick whether the last commands took effect, from the
evidence each form has (COMMAND_ACK, the servo echo); pure: the tick hands it the times
(docs/service.md "Command fate and no_actuation").
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from autopilot.config import ActuationConfig, OutputConfig
from autopilot.link import mavlink

_F32 = struct.Struct("<f")
# COMMAND_LONG's payload after param1 and param2: param3..7, command, target system and
# component, confirmation (pymavlink's field order for the wire, largest types first).
_COMMAND_LONG_TAIL = struct.Struct("<5fHBBB")

RC_IGNORE = 65535  # UINT16_MAX: "ignore this field" on every RC override channel


@dataclass(frozen=True)
class Sent:
    """What one command put on the wire."""

    angle_rad: float  # the angle the vehicle will apply (after clamping and quantization)
    raw: float  # PWM (us) or normalized actuator value
    sent: bool = True  # whether the link put it on the wire (False: it never left)


class Sender(Protocol):
    """The part of :class:`autopilot.link.Link` an output needs."""

    def send(self, msg: Any) -> bool: ...

    def send_as(self, msg: Any, sysid: int, compid: int) -> bool: ...


class ElevatorOutput(Protocol):
    """Sends one elevator command."""

    form: str
    limit_rad: float

    def command(self, angle_rad: float) -> Sent:
        """Encode and send ``angle_rad`` (finite); returns what was sent."""

    def reconfigure(self, limit_rad: float) -> None:
        """Live settings changed: the clamp follows ``control.law.elevator_limit_rad``."""


class _Form:
    """What every form shares: its clamp, the one fin limit
    (``control.law.elevator_limit_rad``; :func:`autopilot.config.check` keeps it within
    the servo's travel ``output.pwm.limit_rad``), and following it on a live change."""

    limit_rad: float

    def reconfigure(self, limit_rad: float) -> None:
        self.limit_rad = limit_rad


def _checked(angle_rad: float, limit_rad: float) -> float:
    if not math.isfinite(angle_rad):
        raise ValueError(f"refusing a non-finite elevator command {angle_rad!r}")
    return max(-limit_rad, min(limit_rad, angle_rad))


class ServoOutput(_Form):
    """MAV_CMD_DO_SET_SERVO to the flight controller."""

    form = "servo"

    def __init__(self, link: Sender, cfg: OutputConfig, target: tuple[int, int], limit_rad: float):
        self.link, self.pwm, self.servo, self.target = link, cfg.pwm, cfg.servo, target
        self.limit_rad = limit_rad
        # Only param2 (the PWM) changes from tick to tick: the rest of the COMMAND_LONG
        # payload is packed once. A link without send_payload (a test double) gets the
        # pymavlink message.
        self._send_payload = getattr(link, "send_payload", None)
        self._head = _F32.pack(float(self.servo))
        self._tail = _COMMAND_LONG_TAIL.pack(
            0.0, 0.0, 0.0, 0.0, 0.0, mavlink.MAV_CMD_DO_SET_SERVO, target[0], target[1], 0
        )

    def _message(self, pwm: int) -> Any:
        return mavlink.MAVLink_command_long_message(
            self.target[0],
            self.target[1],
            mavlink.MAV_CMD_DO_SET_SERVO,
            0,
            float(self.servo),
            float(pwm),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def command(self, angle_rad: float) -> Sent:
        pwm = self.pwm.angle_to_pwm(_checked(angle_rad, self.limit_rad))
        if self._send_payload is None:
            ok = self.link.send(self._message(pwm))
        else:
            payload = self._head + _F32.pack(float(pwm)) + self._tail
            ok = self._send_payload(
                mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
                mavlink.MAVLink_command_long_message.crc_extra,
                payload,
                lambda: self._message(pwm),
            )
        return Sent(self.pwm.pwm_to_angle(pwm), float(pwm), ok is not False)


class RcOverrideOutput(_Form):
    """RC_CHANNELS_OVERRIDE on one channel, sent as the vehicle's GCS system id."""

    form = "rc_override"

    def __init__(self, link: Sender, cfg: OutputConfig, target: tuple[int, int], limit_rad: float):
        self.link, self.pwm, self.channel, self.target = link, cfg.pwm, cfg.rc_channel, target
        self.gcs = (cfg.gcs_sysid, cfg.gcs_compid)
        self.limit_rad = limit_rad

    def command(self, angle_rad: float) -> Sent:
        pwm = self.pwm.angle_to_pwm(_checked(angle_rad, self.limit_rad))
        chans = [RC_IGNORE] * 18
        chans[self.channel - 1] = pwm
        msg = mavlink.MAVLink_rc_channels_override_message(self.target[0], self.target[1], *chans)
        ok = self.link.send_as(msg, *self.gcs)
        return Sent(self.pwm.pwm_to_angle(pwm), float(pwm), ok is not False)


class ActuatorOutput(_Form):
    """MAV_CMD_DO_SET_ACTUATOR (PX4): normalized -1..1 in one of param1..6."""

    form = "actuator"

    def __init__(self, link: Sender, cfg: OutputConfig, target: tuple[int, int], limit_rad: float):
        self.link, self.pwm, self.target = link, cfg.pwm, target
        self.index, self.set_index = cfg.actuator_index, cfg.actuator_set
        self.limit_rad = limit_rad

    def command(self, angle_rad: float) -> Sent:
        value = self.pwm.angle_to_normalized(_checked(angle_rad, self.limit_rad))
        params = [math.nan] * 6
        params[self.index - 1] = value
        msg = mavlink.MAVLink_command_long_message(
            self.target[0],
            self.target[1],
            mavlink.MAV_CMD_DO_SET_ACTUATOR,
            0,
            *params,
            float(self.set_index),
        )
        ok = self.link.send(msg)
        return Sent(self.pwm.normalized_to_angle(value), value, ok is not False)


FORMS: dict[str, Callable[[Sender, OutputConfig, tuple[int, int], float], ElevatorOutput]] = {
    "servo": ServoOutput,
    "rc_override": RcOverrideOutput,
    "actuator": ActuatorOutput,
}


def make_output(
    link: Sender, cfg: OutputConfig, target: tuple[int, int], limit_rad: float
) -> ElevatorOutput:
    """The configured output form, clamping to ``limit_rad`` (the fin limit)."""
    return FORMS[cfg.form](link, cfg, target, limit_rad)


# ------------------------------------------------------------------ command fate
#: The command each acknowledged form sends (RC override has no COMMAND_ACK).
ACKED_COMMAND = {
    "servo": mavlink.MAV_CMD_DO_SET_SERVO,
    "actuator": mavlink.MAV_CMD_DO_SET_ACTUATOR,
}
#: Fates in which the commands took effect, as far as the evidence goes.
GOOD_FATES = ("accepted", "echoed", "pending", "unconfirmed")
#: Fates in which they did not: the tick is not ``control``.
BAD_FATES = ("not_sent", "refused", "unanswered", "contradicted")
_RESULT_NAMES = {
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
    mavlink.MAV_RESULT_DENIED: "denied",
    mavlink.MAV_RESULT_UNSUPPORTED: "unsupported",
    mavlink.MAV_RESULT_FAILED: "failed",
}


@dataclass(frozen=True)
class Fate:
    """What became of the last commands: ``fate`` (one of :data:`GOOD_FATES` or
    :data:`BAD_FATES`) and, when bad, why (for the record, STATUSTEXT and the log)."""

    fate: str
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.fate in GOOD_FATES


class CommandFate:
    """The fate of one output form's commands, from the evidence that form has.

    Bad fates, in precedence order: **not sent** (the command did not leave), **refused** (the
    newest COMMAND_ACK of the form's command is not ACCEPTED), **unanswered**
    (``ack_timeout_ticks`` commands in a row with no ACK of their kind: one lost ACK is not a
    fault) and **contradicted** (a fresh servo echo far from every recent command for
    ``echo_contradict_s``, or a flowing echo that shows the output not driven; it ends only
    when the echo agrees *away from* where it stuck, and a gap in the echo keeps it). Good
    fates: ``accepted``, ``echoed``, ``pending``, ``unconfirmed`` (no evidence at all; the
    reason says so). The thresholds and why: docs/service.md "Command fate and no_actuation".
    """

    def __init__(self, form: str, cfg: ActuationConfig) -> None:
        self.form = form
        self.command = ACKED_COMMAND.get(form)  # None: no ACK for this form
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget every piece of evidence (a new link, a new output)."""
        self._history: deque[tuple[float, float]] = deque()  # (t_s, angle) sent
        self._unacked = 0  # commands left since the last ACK of their kind
        self._acks = 0
        self._result: int | None = None  # newest final ACK result
        self._not_sent = ""  # why the last command did not leave ("" = it left)
        self._contra_since: float | None = None
        self._stuck_rad: float | None = None  # the echo when it was found contradicting
        self._seen = ""  # what the echo showed once found contradicting ("" = it is not)

    def reconfigure(self, cfg: ActuationConfig) -> None:
        self.cfg = cfg

    @property
    def uses_ack(self) -> bool:
        """Whether this form's commands are answered (and the vehicle is expected to)."""
        return self.command is not None and self.cfg.ack_timeout_ticks > 0

    def sent(self, t_s: float, angle_rad: float, left: bool, why: str = "") -> None:
        """One command of this tick: what it asked for and whether it left."""
        if not left:
            self._not_sent = why or "the link failed to send it"
            return
        self._not_sent = ""
        self._unacked += 1
        hist = self._history
        hist.append((t_s, angle_rad))
        keep = t_s - self.cfg.echo_latency_s
        # keep the newest command older than the window too: it was in force at its start
        while len(hist) > 2 and hist[1][0] <= keep:
            hist.popleft()

    def on_ack(self, command: int, result: int) -> bool:
        """A COMMAND_ACK addressed to us; True if it answers this form's command."""
        if self.command is None or command != self.command:
            return False
        if result == mavlink.MAV_RESULT_IN_PROGRESS:
            return True  # not an answer yet
        self._acks += 1
        self._unacked = 0
        self._result = int(result)
        return True

    def _echo(self, t_s: float, echo_rad: float | None, undriven: str) -> str:
        """ "" or why the echo contradicts the commands (held long enough: contradicted)."""
        if undriven and self._history:  # the stream flows, the output shows no command
            hold_s = self.cfg.echo_latency_s + self.cfg.echo_contradict_s
            return self._held(t_s, f"servo echo {undriven}", hold_s)
        if echo_rad is None or not math.isfinite(echo_rad) or not self._history:
            if self._seen and self._history:  # contradicted: a gap in the echo proves nothing
                return self._contra_text(self._seen, t_s)
            self._contra_since = None
            return ""
        lo = min(a for _, a in self._history)
        hi = max(a for _, a in self._history)
        off = max(lo - echo_rad, echo_rad - hi, 0.0)
        tol = self.cfg.echo_tolerance_rad
        stuck = self._stuck_rad
        if off <= tol and (stuck is None or abs(echo_rad - stuck) > tol):
            self._contra_since = self._stuck_rad = None
            self._seen = ""
            return ""
        seen = f"servo echo {math.degrees(echo_rad):+.1f}deg"
        if off <= tol:  # agreeing where it was stuck proves nothing: still contradicted
            return self._contra_text(seen, t_s)
        text = self._held(t_s, seen, self.cfg.echo_contradict_s)
        if text and self._stuck_rad is None:
            self._stuck_rad = echo_rad
        return text

    def _held(self, t_s: float, seen: str, hold_s: float) -> str:
        """The contradiction text once the echo has disagreed for ``hold_s``."""
        if self._contra_since is None:
            self._contra_since = t_s
        if t_s - self._contra_since + 1e-9 < hold_s:
            return ""
        self._seen = seen
        return self._contra_text(seen, t_s)

    def _contra_text(self, seen: str, t_s: float) -> str:
        lo = min(a for _, a in self._history)
        hi = max(a for _, a in self._history)
        held = t_s - (self._contra_since if self._contra_since is not None else t_s)
        span = f"{math.degrees(lo):+.1f}..{math.degrees(hi):+.1f}deg"
        return f"{seen}, commanded {span} for {held:.1f}s"

    def verdict(self, t_s: float, echo_rad: float | None, undriven: str = "") -> Fate:
        """The fate at tick time ``t_s`` from the evidence so far; ``echo_rad`` is the fresh
        servo echo (None: no fresh one); ``undriven`` says how a fresh echo shows the output
        not driven (e.g. ``servo9 reads 0 (not driven)``; "" when it does not)."""
        contra = self._echo(t_s, echo_rad, undriven)
        if self._not_sent:
            return Fate("not_sent", f"command not sent: {self._not_sent}")
        if self.uses_ack:
            r = self._result
            if r is not None and r != mavlink.MAV_RESULT_ACCEPTED:
                name = _RESULT_NAMES.get(r, f"result {r}")
                return Fate("refused", f"command refused by the vehicle ({name})")
            if self._unacked >= self.cfg.ack_timeout_ticks:
                return Fate("unanswered", f"no COMMAND_ACK for {self._unacked} commands")
        if contra:
            return Fate("contradicted", contra)
        if self.uses_ack:
            return Fate("accepted" if self._result is not None else "pending")
        if echo_rad is not None and math.isfinite(echo_rad):
            return Fate("echoed")
        return Fate("unconfirmed", "no fresh servo echo (SERVO_OUTPUT_RAW): nothing confirms")
