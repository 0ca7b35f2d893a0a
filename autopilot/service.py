"""The onboard service: builds the parts, runs one ``asyncio.TaskGroup`` and orders the tick.

Each decoded message is dispatched (telemetry, lockstep clock, GCS side, depth reference)
in the link's protocol callback; the link's receive budget bounds that work per event-loop
turn, so no queue sits between a frame and its tick. The tasks: ``tick`` (assess, choose
the mode with :mod:`autopilot.commander`, send exactly one elevator command, then the
status, announcements, record row and systemd ping; in lockstep a due frame's tick runs
in its datagram callback), ``heartbeat`` (ours, vehicle heartbeat loss, rate requests:
:mod:`autopilot.rates`), ``status`` (NAMED_VALUE_FLOAT, tlog flushes), ``fc_params``
(:mod:`autopilot.depth_ref`) and ``stop`` (SIGTERM/SIGINT). What a ground station
changes is owned by :mod:`autopilot.live`. On the way out: the elevator safe, a
STATUSTEXT, a POWEROFF heartbeat, the record flushed (docs/service.md "Architecture").
"""

from __future__ import annotations

import asyncio
import gc
import math
import selectors
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from autopilot import commander as cmdr
from autopilot import logs
from autopilot.actuation import ActuationWatch
from autopilot.authority_action import AuthorityAction, monitor_status
from autopilot.clock import Clock, Tick, VehicleClock, WallClock
from autopilot.commander import Announcement, Commander
from autopilot.config import ServiceConfig
from autopilot.control.types import Controller, ControlStatus
from autopilot.depth_ref import REFERENCE_KINDS, DepthReferenceKeeper
from autopilot.failsafe import Assessment, Failsafe, Transition
from autopilot.gcs import CONTROLLER_CHOICES, Gcs
from autopilot.link import Link, mavlink
from autopilot.live import ControllerFactory, LiveSettings
from autopilot.logs import RateLimit
from autopilot.output import CommandFate, make_output
from autopilot.published import StateValues, internals, tick_row
from autopilot.rates import RateRequests
from autopilot.record import FlightRecord
from autopilot.sdnotify import Notifier
from autopilot.signing import start_signing, telemetry_trusted
from autopilot.telemetry import Telemetry

WAITING_LOG_S = 5.0  # "waiting for vehicle" is logged this often until its first heartbeat
STATS_LOG_S = 60.0  # the counters are logged this often (and at exit)
LOG_FLUSH_S = 5.0  # lines held back by the log rate limit are reported (counted) this often
# Counters (of the link, the GCS handler and the service) that each mean one bad input
# rejected; with the telemetry's rejections and every ``refused_*`` they make
# Service.rejections(), in the flight record and NAMED_VALUE_FLOAT ``rejected``.
REJECTION_KEYS = (
    "bad_data", "bad_signature", "unknown_msg", "parse_error", "rx_truncated", "rx_empty",
    "rejected_sysid", "targets_rejected", "param_rejected", "param_unknown",
    "commands_unsupported", "ignored_msgs", "handler_error", "rx_over_budget",
)  # fmt: skip
_REJECTION_SET = frozenset(REJECTION_KEYS)


def default_factory(cfg: Any, name: str) -> Controller:
    """The control core's factory (imported late so tests can run without it)."""
    from autopilot.control.factory import make_controller

    return make_controller(cfg, name)


def event_loop() -> asyncio.AbstractEventLoop:
    """The service's event loop: a selector loop on ``select()``.

    asyncio's default epoll selector rounds every timeout *up* to a whole millisecond,
    so a timer wakes up to 1 ms late; ``select()`` takes microseconds. With a handful
    of descriptors its cost is the same, and the tick deadline needs no blocking sleep.
    """
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


def run(coro: Any) -> Any:
    """Run ``coro`` to completion on :func:`event_loop` (``asyncio.run`` equivalent)."""
    with asyncio.Runner(loop_factory=event_loop) as runner:
        return runner.run(coro)


def expand_path(path: str | None) -> str | None:
    """``{start}`` in a record/tlog path becomes the UTC start time (one file per run)."""
    if path is None:
        return None
    return path.replace("{start}", time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()))


class _Stop(Exception):
    """Raised by the ``stop`` task to end the TaskGroup."""


class Service:
    """The autopilot service for one vehicle link."""

    def __init__(
        self,
        cfg: ServiceConfig,
        *,
        controller_factory: ControllerFactory = default_factory,
        notifier: Notifier | None = None,
        log: Any = None,
    ) -> None:
        self.notifier = notifier if notifier is not None else Notifier()
        self.log = log if log is not None else logs.get("service")
        # What a ground station changes in flight (config, controller, target): its owner.
        self.live = LiveSettings(cfg, controller_factory, self.log)
        self.vehicle_clock = cfg.clock == "vehicle"
        self.stats: Counter[str] = Counter()
        self.link = Link(
            cfg.link.connect,
            on_message=self._on_message,
            source_system=cfg.link.source_system,
            source_component=cfg.link.source_component,
            baud=cfg.link.baud,
            tlog_path=expand_path(cfg.record.tlog),
        )
        start_signing(self.link, cfg.link, self.log)
        self.vehicle = (cfg.link.vehicle_system, cfg.link.vehicle_component)
        self.telemetry = Telemetry(
            cfg.telemetry,
            cfg.output.pwm,
            *self.vehicle,
            on_restart=self._vehicle_restarted,
            frame_s=cfg.period_s,
        )
        self._input_events: list[str] = []  # outside values refused or held: the next row's
        self.failsafe = Failsafe(cfg.failsafe, cfg.telemetry, cfg.control.vehicle.min_speed_mps)
        self.commander = Commander()  # the tick's mode policy (what it has announced)
        self.output = make_output(
            self.link, cfg.output, self.vehicle, cfg.control.law.elevator_limit_rad
        )
        self.fate = CommandFate(cfg.output.form, cfg.actuation)  # what became of the commands
        self.gcs = Gcs(self.link, cfg, owner=self.live, log=self.log)
        self.depth_ref = DepthReferenceKeeper(
            cfg.telemetry, cfg.output, self.link, self.vehicle, self.telemetry, self.gcs,
            self.stats, self.log, self._input_events,
        )  # fmt: skip
        self.authority = AuthorityAction(cfg.authority, self.gcs, self.link, self.vehicle, self.log)
        self.actuation = ActuationWatch(cfg.actuation, self.gcs, self.log)
        acts = (self.fate, self.actuation)
        self.live.attach(self.gcs, self.failsafe, self.output, self.authority, acts)
        self.clock: Clock
        if self.vehicle_clock:
            self.clock = VehicleClock(
                cfg.period_s, cfg.failsafe.link_timeout_s, on_mismatch=self._period_mismatch
            )
        else:
            self.clock = WallClock(cfg.period_s, cfg.fine_wait_s)
        record_path = expand_path(cfg.record.path)
        self.record: FlightRecord | None = None
        self._record_problem = ""  # why the record could not be opened (reported in run())
        if record_path:
            try:
                self.record = FlightRecord.from_config(record_path, cfg.record)
            except OSError as exc:  # unwritable path: fly without a record, and say so
                self.stats["record_error"] += 1
                self._record_problem = f"{record_path}: {exc.strerror or exc}"
        self.rates = RateRequests(
            self.link, self.vehicle, self.telemetry.requests(cfg.tick_hz, self.vehicle_clock),
            self.stats, self.log,
        )  # fmt: skip
        self._waiting_log = RateLimit(1.0 / WAITING_LOG_S, 1)
        self._t0 = self.live.t0
        self.last_command_rad = self.failsafe.safe_elevator_rad
        # Why the last command could not leave ("" = it did): the next ticks stay in
        # failsafe until one gets through, so a link that cannot send is announced once.
        self._tx_problem = ""
        self._state = StateValues()  # published the tick they change
        self._status: tuple[Controller | None, ControlStatus | None] = (None, None)
        self.mode = "failsafe"
        self.ticks = 0
        self.stopping = False
        self.latencies_s: list[float] = []  # telemetry arrival -> command sent (bench)
        self.work_s: list[float] = []  # tick start -> command sent (bench)
        self.keep_latencies = False
        self.on_tick: Callable[[Tick, dict[str, Any]], None] | None = None

    # The live settings' owner holds these (autopilot.live): read here, changed there.
    @property
    def cfg(self) -> ServiceConfig:
        return self.live.cfg

    @property
    def controller(self) -> Controller:
        return self.live.controller

    @property
    def engaged(self) -> bool:
        return self.live.engaged

    @property
    def target_depth_m(self) -> float | None:
        return self.live.target_depth_m

    @property
    def last_status(self) -> ControlStatus | None:
        """The controller's last status snapshot (None since a controller switch)."""
        ctl, st = self._status
        return st if ctl is self.live.controller else None

    def reconfigure(self, new: ServiceConfig) -> None:
        """Hand a new configuration to every part (:meth:`LiveSettings.reconfigure`)."""
        self.live.reconfigure(new)

    # ------------------------------------------------------------------ run
    async def run(self, stop: asyncio.Event) -> int:
        """Run until ``stop`` is set; returns the process exit status (0 clean)."""
        code = 0
        await self.link.open()
        self.log.info(
            "started",
            connect=self.cfg.link.connect,
            clock=self.cfg.clock,
            tick_hz=self.cfg.tick_hz,
            controller=self.controller_name,
            output=self.cfg.output.form,
            record=self.cfg.record.path,
        )
        self._announce_speed_source()
        if self.telemetry.depth_ref is None:
            self.log.info(
                "no depth reference yet: failsafe until the flight controller's "
                f"BARO{self.depth_ref.baro}_GND_PRESS is read (or a surface calibration)"
            )
        if self.record is not None and self.record.cut_bytes:  # a crash cut its last row
            self.log.warning("flight record: the cut last row of the previous run removed",
                             path=self.record.path, bytes=self.record.cut_bytes)  # fmt: skip
        if self._record_problem:
            self._say(cmdr.record_failing(self._record_problem, opened=False))
        self._send_heartbeat()
        self.rates.request("start")
        # Everything built so far lives for the whole run: keep the collector from walking
        # it during ticks (a full collection of the import-time heap is a multi-ms pause).
        gc.collect()
        gc.freeze()
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._tick_task(), name="tick")
                tg.create_task(self._heartbeat_task(), name="heartbeat")
                tg.create_task(self._status_task(), name="status")
                tg.create_task(self.depth_ref.run(), name="fc_params")
                tg.create_task(self._stop_task(stop), name="stop")
        except* _Stop:
            pass
        except* Exception as group:
            code = 1
            for exc in group.exceptions:
                self.log.error("task failed", error=repr(exc), exc_info=exc)
        finally:
            self._shutdown()
        return code

    async def _stop_task(self, stop: asyncio.Event) -> None:
        await stop.wait()
        raise _Stop

    def _shutdown(self) -> None:
        self.stopping = True
        self.notifier.stopping()
        try:
            sent = self.output.command(self.failsafe.safe_elevator_rad)
            self.last_command_rad = sent.angle_rad
            self._say(cmdr.stopping())
            self._send_heartbeat()
        except Exception as exc:
            self.log.error("safe command on exit failed", error=repr(exc))
        if self.record is not None:
            try:
                self.record.close()
            except OSError as exc:  # the last rows did not reach the disk
                self.stats["record_error"] += 1
                self.log.error("flight record close failed", error=str(exc))
        self.log.info("stopped", **self.counters())
        self.link.close()
        self.notifier.close()

    # -------------------------------------------------------------- receive
    def _on_message(self, msg: Any, t_rx: float) -> None:
        try:
            self.dispatch(msg, t_rx)
        except Exception as exc:
            self.stats["handler_error"] += 1
            self.log.warning("message handler failed", type=msg.get_type(), error=repr(exc))

    def dispatch(self, msg: Any, t_rx: float) -> None:
        """Route one decoded message."""
        kind = msg.get_type()
        tel = self.telemetry
        if tel.is_vehicle(msg):
            if self.link.signing and not telemetry_trusted(
                msg, self.cfg.link.accept_unsigned_telemetry, self.stats, self.log
            ):
                return
            first = kind == "HEARTBEAT" and tel.heartbeat_rx_s is None
            tel.handle_vehicle(msg, kind, t_rx)
            if first:
                self.log.info("vehicle found", sysid=msg.get_srcSystem(), type=msg.type)
                self.rates.renew("vehicle found")
                self.depth_ref.vehicle_seen.set()
            if kind in REFERENCE_KINDS:
                self.depth_ref.on_message(msg, kind)
            if kind == "SYSTEM_TIME":
                if self.vehicle_clock:
                    assert isinstance(self.clock, VehicleClock)
                    self.clock.on_frame(int(msg.time_boot_ms), t_rx)
            elif kind == "HEARTBEAT":
                self.authority.on_heartbeat(msg)
            elif kind == "COMMAND_ACK":
                self.authority.on_ack(msg)
                if getattr(msg, "target_system", 0) in (0, self.link.mav.srcSystem) and getattr(
                    msg, "target_component", 0
                ) in (0, self.link.mav.srcComponent):  # ours, not another sender's answer
                    self.fate.on_ack(msg.command, msg.result)
                ok = msg.result == mavlink.MAV_RESULT_ACCEPTED
                self.stats["vehicle_ack_ok" if ok else "vehicle_ack_refused"] += 1
                if ok and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    self.rates.on_ack()
            return
        if not self.gcs.handle(msg):
            self.stats["ignored_msgs"] += 1

    # ---------------------------------------------------------------- speed
    def _announce_speed_source(self) -> None:
        """Said once at start: where the controller's forward speed comes from."""
        tel = self.cfg.telemetry
        if tel.speed_source == "config":
            self._say(cmdr.no_speed_source(tel.speed_mps))
        else:
            self.log.info("speed source", source=tel.speed_source, fallback_mps=tel.speed_mps)

    def _speed_changed(self) -> None:
        """A speed source's reading became unusable (the configured speed is used) or
        usable again: one STATUSTEXT and log line per change."""
        tel = self.cfg.telemetry
        measured, problem = self.failsafe.speed_measured, self.failsafe.speed_problem
        say = self.commander.speed(tel.speed_source, measured, tel.speed_mps, problem)
        if say is not None:
            self._say(say)
            self._input_events.append(
                "speed_measured" if measured else f"speed_fallback: {problem}"
            )

    # ----------------------------------------------------------------- tick
    def _stalled(self) -> bool:
        """Test hook (watchdog tests, off by default): the tick is to stop now."""
        stall = self.cfg.debug.stall_tick_after_s
        return stall is not None and time.monotonic() - self._t0 >= stall

    def _tick_now(self, tick: Tick) -> bool:
        """Lockstep: run a due frame's tick in the frame's callback (no event-loop pass).

        False hands it to the tick task instead: the stall hook stops the tick there.
        """
        if self._stalled():
            assert isinstance(self.clock, VehicleClock)
            self.clock.on_due = None
            return False
        self.tick(tick)
        return True

    async def _tick_task(self) -> None:
        if isinstance(self.clock, VehicleClock):
            self.clock.on_due = self._tick_now  # what the clock raises from it ends us here
        while True:
            tick = await self.clock.next_tick()
            if self._stalled():
                self.log.warning("debug.stall_tick_after_s: tick stalled on purpose")
                await asyncio.Event().wait()  # the tick stops; every other task runs on
            self.tick(tick)

    def tick(self, tick: Tick) -> None:
        """One control tick: assess, control or stay safe, send one command, record."""
        now = time.monotonic()
        if tick.timed_out:
            a = Assessment(
                None, "link", f"no vehicle frame for {self.cfg.failsafe.link_timeout_s:g}s"
            )
        else:
            a = self.failsafe.assess(
                self.telemetry, now, tick.vehicle_ms, self.vehicle_clock, self.last_command_rad
            )
        if self._tx_problem and a.ok:  # the last command could not leave: nor will this one
            a = Assessment(None, "link_tx", f"cannot send: {self._tx_problem}")
        control, transition = self.failsafe.update(a)
        if transition is not None:
            self._announce(transition)
        if self.target_depth_m is None and a.meas is not None:
            self.live.hold(a.meas.depth_m)
        # What became of the last commands (ACK, servo echo): a fin that does not act is not
        # flown (docs/service.md "Command fate and no_actuation").
        fate = self.fate.verdict(tick.t_s, *self._echo(now, tick))
        if self.actuation.update(fate, tick.t_s) and self.cfg.failsafe.reset_on_resume:
            self.controller.reset()
        status: ControlStatus | None = None
        stepped = False  # the controller stepped: its status snapshot is taken after the send
        cmd = self.failsafe.safe_elevator_rad
        plan = cmdr.plan(self.engaged, control, a.meas is not None, self.actuation.holds_safe,
                         self.target_depth_m is not None)  # fmt: skip
        mode = cmdr.FAILSAFE
        if plan == cmdr.OFF:
            mode, cmd = cmdr.OFF, 0.0
        elif plan == cmdr.HOLD_SAFE and a.meas is not None:
            mode = cmdr.NO_ACTUATION
            cmd, _ = self.failsafe.envelope_command(self.failsafe.safe_elevator_rad, a.meas)
        elif plan == cmdr.STEP and a.meas is not None and self.target_depth_m is not None:
            target_m = self.failsafe.control_target(self.target_depth_m)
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
            self._tx_problem = ""
        else:  # the record must not say "control" for a command that never left
            self.stats["command_not_sent"] += 1
            self._tx_problem = self.link.unable() or "the link failed to send it"
        mode, forced = cmdr.sent_mode(mode, sent.sent)
        if forced:
            self._force("link_tx", f"cannot send: {self._tx_problem}")
        # Everything below waits for the command: in lockstep it overlaps the vehicle's step.
        if a.meas is not None:
            self._speed_changed()
        if stepped:
            try:
                status = self.controller.status()
            except Exception as exc:  # the command left; the next tick is in failsafe
                self.stats["controller_error"] += 1
                self.log.error("controller status failed", error=repr(exc), exc_info=exc)
                self._force("controller", f"controller error {type(exc).__name__}")
        self.mode = mode
        self.ticks += 1
        self._state.publish(self.gcs, self._t0, mode == "failsafe", self.actuation, self.fallback)
        id_change = ""  # the record's identifier_change: the tick the health changes
        if status is not None:
            self._status = (self.controller, status)
            id_change, say = self.commander.identifier(status.fallback, tick.t_s)
            self._say(say)
        self._align(tick)
        self._latency(tick, t_sent)
        if self.keep_latencies:
            self.work_s.append(t_sent - now)
        row = self._row(tick, a, sent.angle_rad, status, mode)
        row["identifier_change"] = id_change
        if self._input_events:
            row["input_event"] = "; ".join(self._input_events)
            self._input_events.clear()
        if self.record is not None:
            try:
                self.record.write(row)
            except OSError as exc:  # disk full or gone: keep flying, say it once
                if not self.stats["record_error"]:
                    self._say(cmdr.record_failing(str(exc), opened=True))
                self.stats["record_error"] += 1
        if self.on_tick is not None:
            self.on_tick(tick, row)
        # systemd hears from the tick loop only: if it stalls, the pings stop. A tick in
        # failsafe (no telemetry, no frames) still pings: the loop is alive and safe.
        self.notifier.ready(f"ticking at {self.cfg.tick_hz:g} Hz")
        self.notifier.watchdog(t_sent)

    def _align(self, tick: Tick) -> None:
        """Wall clock: slew the tick phase towards just after the ATTITUDE arrivals."""
        if isinstance(self.clock, WallClock) and self.cfg.align_to_telemetry:
            p = self.telemetry.pitch
            self.clock.align(tick, p.t_rx_s if p is not None else None, self.cfg.align_margin_s)

    def _echo(self, now: float, tick: Tick) -> tuple[float | None, str]:
        """The fresh servo echo's angle, or (None, why it shows no command / "": none)."""
        tm, stale_s = self.telemetry, self.cfg.failsafe.stale_s
        for s in (tm.servo_undriven, tm.elevator):
            if s is not None and tm.age_s(s, now, tick.vehicle_ms, self.vehicle_clock) <= stale_s:
                return (s.value, "") if s.valid else (None, s.reason)
        return None, ""

    def _latency(self, tick: Tick, t_sent: float) -> None:
        if not self.keep_latencies or tick.timed_out:
            return
        p = self.telemetry.pitch  # the newest attitude sample the tick used
        if p is not None:
            self.latencies_s.append(t_sent - p.t_rx_s)

    def _row(
        self,
        tick: Tick,
        a: Assessment,
        cmd_rad: float,
        status: ControlStatus | None,
        mode: str,
    ) -> dict[str, Any]:
        return tick_row(
            tick, self.telemetry, a.meas, cmd_rad, status, target_m=self.live.target_or_nan(),
            controller=self.controller_name, mode=mode, reason=self._mode_reason(mode),
            authority=self.authority.values(), rejected=self.rejections(),
            fate=self.actuation.fate.fate,
        )  # fmt: skip

    def _mode_reason(self, mode: str) -> str:
        """Why a tick is not ``control`` (the record's ``failsafe_reason``)."""
        if mode == "failsafe":
            return self.failsafe.reason
        if mode == "no_actuation":
            return self.actuation.fate.reason
        return self.authority.status.reason if mode == "authority_lost" else ""

    def _announce(self, t: Transition) -> None:
        self._say(cmdr.failsafe_announcement(t.kind, t.reason, self.failsafe.code))
        if t.kind == "resume" and self.cfg.failsafe.reset_on_resume:
            self.controller.reset()

    def _force(self, code: str, reason: str) -> None:
        """Force the failsafe (a controller error, a command that could not leave)."""
        t = self.failsafe.force(code, reason)
        if t is not None:
            self._announce(t)

    def _say(self, say: Announcement | None) -> None:
        """Send one announcement: its STATUSTEXT and its log line (the one place the
        service's own texts leave; the parts say theirs through ``gcs.statustext``)."""
        if say is None:
            return
        self.gcs.statustext(say.severity, say.text)
        if say.event:
            getattr(self.log, say.level)(say.event, **say.fields)

    @property
    def fallback(self) -> bool:
        """The identifier's estimates are not in use (as last announced)."""
        return self.commander.fallback

    # ------------------------------------------------------ heartbeat, rates
    @property
    def controller_name(self) -> str:
        return self.live.controller_name

    def system_status(self) -> int:
        """Truthful MAV_STATE for our heartbeat (:func:`autopilot.commander.system_state`)."""
        return cmdr.system_state(self.stopping, self.engaged, self.ticks, self.failsafe.code,
                                 self.mode, self.actuation.escalated)  # fmt: skip

    def _send_heartbeat(self) -> None:
        self.gcs.heartbeat(self.system_status(), CONTROLLER_CHOICES.index(self.controller_name))

    async def _heartbeat_task(self) -> None:
        period = 1.0 / self.cfg.gcs.heartbeat_hz
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        while True:
            deadline += period
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            self._send_heartbeat()
            now = time.monotonic()
            if self.telemetry.heartbeat_rx_s is None and self._waiting_log.allow():
                self.log.info("waiting for vehicle", url=self.cfg.link.connect)
            if self.rates.send_pending():
                continue
            if self.telemetry.check_heartbeat(now):
                self._say(cmdr.heartbeat_lost())
            self.rates.check(self.telemetry, now)

    def _vehicle_restarted(self, why: str) -> None:
        self.depth_ref.baro_recal.set()  # ArduSub calibrates its barometers again at boot
        self._say(cmdr.vehicle_restart(why))
        self.rates.renew("vehicle restart")

    def _period_mismatch(self, step_ms: int, period_ms: float) -> None:
        self._say(cmdr.period_mismatch(step_ms, period_ms))

    # --------------------------------------------------------------- status
    def counters(self) -> dict[str, Any]:
        """Every counter of every part (each rejection, failsafe, timing event), by part."""
        return {
            "ticks": self.ticks,
            "clock": dict(self.clock.stats),
            "link": dict(self.link.stats),
            "failsafes": dict(self.failsafe.counts),
            "telemetry_rejected": dict(self.telemetry.rejected),
            "gcs": dict(self.gcs.stats),
            "service": dict(self.stats),
            "authority": dict(self.authority.stats),
            "actuation": dict(self.actuation.stats),
        }

    def rejections(self) -> int:
        """Every bad input rejected so far, of every kind (the record's ``rejected``)."""
        tel = sum(v for k, v in self.telemetry.rejected.items() if k != "vehicle_restart")
        parts = (self.link.stats, self.gcs.stats, self.stats)  # one pass over each (per tick)
        keys = _REJECTION_SET
        return tel + sum(
            v for c in parts for k, v in c.items() if k in keys or k.startswith("refused_")
        )

    async def _status_task(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        next_stats = loop.time() + STATS_LOG_S
        next_flush = loop.time() + LOG_FLUSH_S
        while True:
            hz = self.cfg.gcs.status_hz
            period = min(1.0, 1.0 / hz) if hz > 0 else 1.0
            deadline = max(deadline + period, loop.time())
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            if hz > 0:
                self._publish_internals()
            try:
                if self.link.tlog is not None:
                    self.link.tlog.maybe_flush(self.cfg.record.flush_s)
            except OSError:
                self.stats["record_error"] += 1
            if loop.time() >= next_flush and isinstance(self.log, logs.LimitedLogger):
                next_flush = loop.time() + LOG_FLUSH_S
                self.log.flush()  # the count of each kind of line the rate limit held back
            if loop.time() >= next_stats:
                next_stats += STATS_LOG_S
                self.log.info("stats", **self.counters())

    def _publish_internals(self) -> None:
        self.gcs.named_values(int((time.monotonic() - self._t0) * 1000), internals(
            self.telemetry, self.last_status, elev_cmd=self.last_command_rad,
            target=self.live.target_or_nan(), failsafe=self.mode == "failsafe",
            no_act=StateValues.no_act(self.actuation),
            fallback=self.fallback, rejected=self.rejections(), authority=self.authority.values(),
        ))  # fmt: skip
