"""One control tick's work, in order: assess, choose the mode, send exactly one elevator
command, learn what became of it, then the record row (docs/service.md "Architecture").

The :class:`Pilot` holds what a tick needs from the tick before (the last command sent,
why the last one could not leave, the controller's last status, the mode, the tick
count) and the parts it asks, each built by the service with its own configuration
section: the failsafe (its section ``failsafe`` and ``telemetry``, live), the output, the
command fate and actuation watch, the authority action and the live settings (controller,
engaged, target). The mode policy is the pure :mod:`autopilot.commander`; what the pilot
concludes is said through one :class:`Announcer`.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from autopilot import commander as cmdr
from autopilot.authority_action import AuthorityAction, monitor_status
from autopilot.clock import Tick
from autopilot.commander import Announcement, Commander
from autopilot.control.types import Controller, ControlStatus
from autopilot.failsafe import Assessment, Failsafe, Transition
from autopilot.live import LiveSettings
from autopilot.output import CommandFate
from autopilot.published import StateValues, internals, tick_row
from autopilot.record import FlightRecord
from autopilot.telemetry import Telemetry


class Announcer:
    """Sends one :class:`~autopilot.commander.Announcement`: its STATUSTEXT (through the
    GCS side's event budget) and its log line. The one place the service's and the
    pilot's own texts leave; the other parts say theirs through ``gcs.statustext``."""

    def __init__(self, gcs: Any, log: Any) -> None:
        self.gcs = gcs
        self.log = log

    def __call__(self, say: Announcement | None) -> None:
        if say is None:
            return
        self.gcs.statustext(say.severity, say.text)
        if say.event:
            getattr(self.log, say.level)(say.event, **say.fields)


@dataclass(frozen=True)
class Flown:
    """What one tick did: its assessment, the angle sent (or that could not leave), when
    it left, the controller's status snapshot (None: not stepped) and the record's
    ``identifier_change``."""

    assessment: Assessment
    cmd_rad: float
    t_sent_s: float
    status: ControlStatus | None
    identifier_change: str


class Pilot:
    """Flies each tick (:meth:`fly`) and writes its row (:meth:`record`)."""

    def __init__(
        self,
        *,
        live: LiveSettings,
        telemetry: Telemetry,
        failsafe: Failsafe,
        output: Any,
        fate: CommandFate,
        actuation: Any,
        authority: AuthorityAction,
        link: Any,
        record: FlightRecord | None,
        gcs: Any,
        say: Announcer,
        stats: Counter[str],
        log: Any,
        input_events: list[str],
        vehicle_clock: bool,
    ) -> None:
        self.live, self.telemetry, self.failsafe = live, telemetry, failsafe
        self.output, self.fate, self.actuation = output, fate, actuation
        self.authority, self.link, self.record_file = authority, link, record
        self.gcs, self.say, self.stats, self.log = gcs, say, stats, log
        # Outside values refused or held (shared with the depth reference): the next row's.
        self.input_events = input_events
        self.vehicle_clock = vehicle_clock
        self.commander = Commander()  # the mode policy's memory (what it has announced)
        self.last_command_rad = failsafe.safe_elevator_rad
        # Why the last command could not leave ("" = it did): the next ticks stay in
        # failsafe until one gets through, so a link that cannot send is announced once.
        self.tx_problem = ""
        self._state = StateValues()  # published the tick they change
        self._status: tuple[Controller | None, ControlStatus | None] = (None, None)
        self.mode = cmdr.FAILSAFE
        self.ticks = 0

    @property
    def controller(self) -> Controller:
        return self.live.controller

    @property
    def last_status(self) -> ControlStatus | None:
        """The controller's last status snapshot (None since a controller switch)."""
        ctl, st = self._status
        return st if ctl is self.live.controller else None

    @property
    def fallback(self) -> bool:
        """The identifier's estimates are not in use (as last announced)."""
        return self.commander.fallback

    # ------------------------------------------------------------------ tick
    def _assess(self, tick: Tick, now: float) -> Assessment:
        """The failsafe's assessment of this tick's inputs (and of the link's last send)."""
        if tick.timed_out:
            why = f"no vehicle frame for {self.failsafe.cfg.link_timeout_s:g}s"
            a = Assessment(None, "link", why)
        else:
            a = self.failsafe.assess(
                self.telemetry, now, tick.vehicle_ms, self.vehicle_clock, self.last_command_rad
            )
        if self.tx_problem and a.ok:  # the last command could not leave: nor will this one
            a = Assessment(None, "link_tx", f"cannot send: {self.tx_problem}")
        return a

    def fly(self, tick: Tick, now: float) -> Flown:
        """Assess, control or stay safe, send one command; the announcements it causes."""
        a = self._assess(tick, now)
        control, transition = self.failsafe.update(a)
        if transition is not None:
            self._announce(transition)
        if self.live.target_depth_m is None and a.meas is not None:
            self.live.hold(a.meas.depth_m)
        # What became of the last commands (ACK, servo echo): a fin that does not act is not
        # flown (docs/service.md "Command fate and no_actuation").
        fate = self.fate.verdict(tick.t_s, *self._echo(now, tick))
        if self.actuation.update(fate, tick.t_s) and self.failsafe.cfg.reset_on_resume:
            self.controller.reset()
        mode, cmd, stepped = self._command(tick, a, control)
        self.authority.update(
            self.actuation.authority_status(monitor_status(self.controller)), tick.t_s
        )
        mode = cmdr.authority_mode(mode, self.authority.lost)
        if mode == cmdr.AUTHORITY_LOST and a.meas is not None:  # the fin does not act: safe
            cmd, _ = self.failsafe.envelope_command(self.failsafe.safe_elevator_rad, a.meas)
        sent = self.output.command(cmd)
        t_sent = time.monotonic()
        self.fate.sent(tick.t_s, sent.angle_rad, sent.sent, "" if sent.sent else self.link.unable())
        if sent.sent:
            self.last_command_rad = sent.angle_rad
            self.tx_problem = ""
        else:  # the record must not say "control" for a command that never left
            self.stats["command_not_sent"] += 1
            self.tx_problem = self.link.unable() or "the link failed to send it"
        mode, forced = cmdr.sent_mode(mode, sent.sent)
        if forced:
            self._force("link_tx", f"cannot send: {self.tx_problem}")
        # Everything below waits for the command: in lockstep it overlaps the vehicle's step.
        if a.meas is not None:
            self._speed_changed()
        status = self._status_after_step() if stepped else None
        self.mode = mode
        self.ticks += 1
        self._state.publish(
            self.gcs, self.live.t0, mode == "failsafe", self.actuation, self.fallback
        )
        id_change = ""  # the record's identifier_change: the tick the health changes
        if status is not None:
            self._status = (self.controller, status)
            id_change, say = self.commander.identifier(status.fallback, tick.t_s)
            self.say(say)
        return Flown(a, sent.angle_rad, t_sent, status, id_change)

    def _command(self, tick: Tick, a: Assessment, control: bool) -> tuple[str, float, bool]:
        """The mode and command before the authority monitor's say, and whether the
        controller stepped (its status snapshot is taken after the send)."""
        cmd = self.failsafe.safe_elevator_rad
        live = self.live
        plan = cmdr.plan(live.engaged, control, a.meas is not None, self.actuation.holds_safe,
                         live.target_depth_m is not None)  # fmt: skip
        if plan == cmdr.OFF:
            return cmdr.OFF, 0.0, False
        if plan == cmdr.HOLD_SAFE and a.meas is not None:
            cmd, _ = self.failsafe.envelope_command(self.failsafe.safe_elevator_rad, a.meas)
            return cmdr.NO_ACTUATION, cmd, False
        if plan != cmdr.STEP or a.meas is None or live.target_depth_m is None:
            return cmdr.FAILSAFE, cmd, False
        target_m = self.failsafe.control_target(live.target_depth_m)
        stepped = False
        try:
            out = self.controller.step(a.meas, target_m, tick.dt_s)
            stepped = True
            problem = "" if math.isfinite(out) else "controller output non-finite"
        except Exception as exc:  # a core bug must not take the elevator with it
            self.stats["controller_error"] += 1
            self.log.error("controller step failed", error=repr(exc), exc_info=exc)
            out, problem = math.nan, f"controller error {type(exc).__name__}"
        mode = cmdr.stepped_mode(problem, self.actuation.active)
        if mode != cmdr.FAILSAFE:  # (a contradicting servo echo: flown on, unbelieved)
            cmd, limited = self.failsafe.envelope_command(out, a.meas)
            if limited:
                self.stats["surface_no_climb"] += 1
        else:
            self._force("controller", problem)
        return mode, cmd, stepped

    def _status_after_step(self) -> ControlStatus | None:
        try:
            return self.controller.status()
        except Exception as exc:  # the command left; the next tick is in failsafe
            self.stats["controller_error"] += 1
            self.log.error("controller status failed", error=repr(exc), exc_info=exc)
            self._force("controller", f"controller error {type(exc).__name__}")
            return None

    def _echo(self, now: float, tick: Tick) -> tuple[float | None, str]:
        """The fresh servo echo's angle, or (None, why it shows no command / "": none)."""
        tm, stale_s = self.telemetry, self.failsafe.cfg.stale_s
        for s in (tm.servo_undriven, tm.elevator):
            if s is not None and tm.age_s(s, now, tick.vehicle_ms, self.vehicle_clock) <= stale_s:
                return (s.value, "") if s.valid else (None, s.reason)
        return None, ""

    def safe(self) -> None:
        """On the way out: the safe position, sent once."""
        sent = self.output.command(self.failsafe.safe_elevator_rad)
        self.last_command_rad = sent.angle_rad

    # ----------------------------------------------------------- announcements
    def _announce(self, t: Transition) -> None:
        self.say(cmdr.failsafe_announcement(t.kind, t.reason, self.failsafe.code))
        if t.kind == "resume" and self.failsafe.cfg.reset_on_resume:
            self.controller.reset()

    def _force(self, code: str, reason: str) -> None:
        """Force the failsafe (a controller error, a command that could not leave)."""
        t = self.failsafe.force(code, reason)
        if t is not None:
            self._announce(t)

    def announce_speed_source(self) -> None:
        """Said once at start: where the controller's forward speed comes from."""
        tel = self.failsafe.tel_cfg
        if tel.speed_source == "config":
            self.say(cmdr.no_speed_source(tel.speed_mps))
        else:
            self.log.info("speed source", source=tel.speed_source, fallback_mps=tel.speed_mps)

    def _speed_changed(self) -> None:
        """A speed source's reading became unusable (the configured speed is used) or
        usable again: one STATUSTEXT and log line per change."""
        tel = self.failsafe.tel_cfg
        measured, problem = self.failsafe.speed_measured, self.failsafe.speed_problem
        say = self.commander.speed(tel.speed_source, measured, tel.speed_mps, problem)
        if say is not None:
            self.say(say)
            self.input_events.append("speed_measured" if measured else f"speed_fallback: {problem}")

    # ---------------------------------------------------------------- publish
    def row(self, tick: Tick, flown: Flown, rejected: int) -> dict[str, Any]:
        """The tick's flight-record row (:func:`autopilot.published.tick_row`)."""
        row = tick_row(
            tick, self.telemetry, flown.assessment.meas, flown.cmd_rad, flown.status,
            target_m=self.live.target_or_nan(), controller=self.live.controller_name,
            mode=self.mode, reason=self.mode_reason(self.mode),
            authority=self.authority.values(), rejected=rejected, fate=self.actuation.fate.fate,
        )  # fmt: skip
        row["identifier_change"] = flown.identifier_change
        if self.input_events:
            row["input_event"] = "; ".join(self.input_events)
            self.input_events.clear()
        return row

    def record(self, tick: Tick, flown: Flown, rejected: int) -> dict[str, Any]:
        """Build the tick's row and write it; a failing disk is said once, flown through."""
        row = self.row(tick, flown, rejected)
        if self.record_file is not None:
            try:
                self.record_file.write(row)
            except OSError as exc:  # disk full or gone: keep flying, say it once
                if not self.stats["record_error"]:
                    self.say(cmdr.record_failing(str(exc), opened=True))
                self.stats["record_error"] += 1
        return row

    def mode_reason(self, mode: str) -> str:
        """Why a tick is not ``control`` (the record's ``failsafe_reason``)."""
        if mode == "failsafe":
            return self.failsafe.reason
        if mode == "no_actuation":
            return self.actuation.fate.reason
        return self.authority.status.reason if mode == "authority_lost" else ""

    def internals(self, rejected: int) -> dict[str, float]:
        """The NAMED_VALUE_FLOAT internals now (:func:`autopilot.published.internals`)."""
        return internals(
            self.telemetry, self.last_status, elev_cmd=self.last_command_rad,
            target=self.live.target_or_nan(), failsafe=self.mode == "failsafe",
            no_act=StateValues.no_act(self.actuation),
            fallback=self.fallback, rejected=rejected, authority=self.authority.values(),
        )  # fmt: skip
