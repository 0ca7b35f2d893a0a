"""The onboard service: builds the parts, runs one ``asyncio.TaskGroup`` and orders the tick.

Each part is handed its own configuration section. Each decoded message is dispatched
(telemetry, lockstep clock, GCS side, depth reference) in the link's protocol callback;
the link's receive budget bounds that work per event-loop turn. The tasks: ``tick``
(:meth:`autopilot.pilot.Pilot.fly`: assess, choose the mode, send exactly one elevator
command; then the clock's phase, the record row and the systemd ping; in lockstep a due
frame's tick runs in its datagram callback), ``heartbeat`` (ours, vehicle heartbeat
loss, rate requests: :mod:`autopilot.rates`), ``status`` (NAMED_VALUE_FLOAT, tlog
flushes), ``fc_params`` (:mod:`autopilot.depth_ref`) and ``stop`` (SIGTERM/SIGINT). What
a ground station changes is owned by :mod:`autopilot.live`. On the way out: the elevator
safe, a STATUSTEXT, a POWEROFF heartbeat, the record flushed (docs/service.md "Architecture").
"""

from __future__ import annotations

import asyncio
import gc
import selectors
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from autopilot import commander as cmdr
from autopilot import logs
from autopilot.actuation import ActuationWatch
from autopilot.authority_action import AuthorityAction
from autopilot.clock import Clock, Tick, VehicleClock, WallClock
from autopilot.config import ServiceConfig
from autopilot.control.types import Controller
from autopilot.counters import Tally
from autopilot.depth_ref import REFERENCE_KINDS, DepthReferenceKeeper
from autopilot.failsafe import Failsafe
from autopilot.gcs import CONTROLLER_CHOICES, Gcs, build_params
from autopilot.link import Link, mavlink
from autopilot.live import ControllerFactory, LiveSettings
from autopilot.logs import RateLimit
from autopilot.output import CommandFate, make_output
from autopilot.pilot import Announcer, Pilot
from autopilot.rates import RateRequests
from autopilot.record import expand_path, open_record
from autopilot.sdnotify import Notifier
from autopilot.signing import start_signing, telemetry_trusted
from autopilot.telemetry import Telemetry

WAITING_LOG_S = 5.0  # "waiting for vehicle" is logged this often until its first heartbeat
STATS_LOG_S = 60.0  # the counters are logged this often (and at exit)
LOG_FLUSH_S = 5.0  # lines held back by the log rate limit are reported (counted) this often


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
        lc = cfg.link
        self.link = Link(lc.connect, on_message=self._on_message, source_system=lc.source_system,
                         source_component=lc.source_component, baud=lc.baud,
                         tlog_path=expand_path(cfg.record.tlog))  # fmt: skip
        start_signing(self.link, cfg.link, self.log)
        self.vehicle = (cfg.link.vehicle_system, cfg.link.vehicle_component)
        self.telemetry = Telemetry(
            cfg.telemetry, cfg.output.pwm, *self.vehicle, on_restart=self._vehicle_restarted,
            frame_s=cfg.period_s, vehicle_clock=self.vehicle_clock,
        )  # fmt: skip
        input_events: list[str] = []  # outside values refused or held: the next row's
        self.failsafe = Failsafe(cfg.failsafe, cfg.telemetry, cfg.control.vehicle.min_speed_mps)
        limit_rad = cfg.control.law.elevator_limit_rad
        output = make_output(self.link, cfg.output, self.vehicle, limit_rad)
        self.fate = CommandFate(cfg.output.form, cfg.actuation)  # what became of the commands
        self.gcs = Gcs(self.link, cfg.link, build_params(cfg), owner=self.live, log=self.log)
        self.say = Announcer(self.gcs, self.log)
        self.depth_ref = DepthReferenceKeeper(
            cfg.telemetry, cfg.output, self.link, self.vehicle, self.telemetry, self.gcs,
            self.stats, self.log, input_events,
        )  # fmt: skip
        self.authority = AuthorityAction(cfg.authority, self.gcs, self.link, self.vehicle, self.log)
        self.actuation = ActuationWatch(cfg.actuation, self.gcs, self.log)
        acts = (self.fate, self.actuation)
        self.live.attach(self.gcs, self.failsafe, output, self.authority, acts)
        self.clock: Clock
        if self.vehicle_clock:
            self.clock = VehicleClock(
                cfg.period_s, cfg.failsafe.link_timeout_s, on_mismatch=self._period_mismatch
            )
            self.clock.start_gate = self.depth_ref.started  # reproducible start (clock.py)
        else:
            self.clock = WallClock(cfg.period_s, cfg.fine_wait_s)
        # why the record could not be opened ("" = it was): reported in run()
        self.record, self._record_problem = open_record(cfg.record)
        if self._record_problem:
            self.stats["record_error"] += 1
        self.pilot = Pilot(
            live=self.live, telemetry=self.telemetry, failsafe=self.failsafe, output=output,
            fate=self.fate, actuation=self.actuation, authority=self.authority, link=self.link,
            record=self.record, gcs=self.gcs, say=self.say, stats=self.stats, log=self.log,
            input_events=input_events, vehicle_clock=self.vehicle_clock,
        )  # fmt: skip
        self.tally = Tally(pilot=self.pilot, clock=self.clock, link=self.link,
                           telemetry=self.telemetry, gcs=self.gcs, stats=self.stats)  # fmt: skip
        self.rates = RateRequests(
            self.link, self.vehicle, self.telemetry.requests(cfg.tick_hz, self.vehicle_clock),
            self.stats, self.log,
        )  # fmt: skip
        self._waiting_log = RateLimit(1.0 / WAITING_LOG_S, 1)
        self._t0 = self.live.t0
        self.stopping = False
        self.latencies_s: list[float] = []  # telemetry arrival -> command sent (bench)
        self.work_s: list[float] = []  # tick start -> command sent (bench)
        self.keep_latencies = False
        self.on_tick: Callable[[Tick, dict[str, Any]], None] | None = None

    # What the live settings' owner (autopilot.live) and the pilot hold: read here.
    @property
    def cfg(self) -> ServiceConfig:
        return self.live.cfg

    @property
    def controller(self) -> Controller:
        return self.live.controller

    @property
    def mode(self) -> str:
        return self.pilot.mode

    @property
    def ticks(self) -> int:
        return self.pilot.ticks

    # ------------------------------------------------------------------ run
    async def run(self, stop: asyncio.Event) -> int:
        """Run until ``stop`` is set; returns the process exit status (0 clean)."""
        code = 0
        await self.link.open()
        cfg = self.cfg
        self.log.info("started", connect=cfg.link.connect, clock=cfg.clock, tick_hz=cfg.tick_hz,
                      controller=self.live.controller_name, output=cfg.output.form,
                      record=cfg.record.path)  # fmt: skip
        self.pilot.announce_speed_source()
        if self.telemetry.depth_ref is None:
            self.log.info(
                "no depth reference yet: failsafe until the flight controller's "
                f"BARO{self.depth_ref.baro}_GND_PRESS is read (or a surface calibration)"
            )
        if self.record is not None and self.record.cut_bytes:  # a crash cut its last row
            self.log.warning("flight record: the cut last row of the previous run removed",
                             path=self.record.path, bytes=self.record.cut_bytes)  # fmt: skip
        if self._record_problem:
            self.say(cmdr.record_failing(self._record_problem, opened=False))
        self._send_heartbeat()
        if not self.vehicle_clock:  # lockstep: in the first frame (vehicle found), every run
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
            self.pilot.safe()
            self.say(cmdr.stopping())
            self._send_heartbeat()
        except Exception as exc:
            self.log.error("safe command on exit failed", error=repr(exc))
        if self.record is not None:
            try:
                self.record.close()
            except OSError as exc:  # the last rows did not reach the disk
                self.stats["record_error"] += 1
                self.log.error("flight record close failed", error=str(exc))
        self.log.info("stopped", **self.tally.counters())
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
        """One control tick: the pilot flies it (assess, mode, one command), then the tick
        phase, the record row and the systemd ping, in that order."""
        now = time.monotonic()
        flown = self.pilot.fly(tick, now)
        # Everything below waits for the command: in lockstep it overlaps the vehicle's step.
        if isinstance(self.clock, WallClock) and self.cfg.align_to_telemetry:
            # slew the tick phase towards just after the ATTITUDE arrivals
            p = self.telemetry.pitch
            self.clock.align(tick, p.t_rx_s if p is not None else None, self.cfg.align_margin_s)
        if self.keep_latencies:
            self._latency(tick, flown.t_sent_s, now)
        row = self.pilot.record(tick, flown, self.tally.rejections())
        if self.on_tick is not None:
            self.on_tick(tick, row)
        # systemd hears from the tick loop only: if it stalls, the pings stop. A tick in
        # failsafe (no telemetry, no frames) still pings: the loop is alive and safe.
        self.notifier.ready(f"ticking at {self.cfg.tick_hz:g} Hz")
        self.notifier.watchdog(flown.t_sent_s)

    def _latency(self, tick: Tick, t_sent: float, t_start: float) -> None:
        """Bench figures: telemetry arrival -> command sent, tick start -> command sent."""
        p = self.telemetry.pitch  # the newest attitude sample the tick used
        if p is not None and not tick.timed_out:
            self.latencies_s.append(t_sent - p.t_rx_s)
        self.work_s.append(t_sent - t_start)

    # ------------------------------------------------------ heartbeat, rates
    def system_status(self) -> int:
        """Truthful MAV_STATE for our heartbeat (:func:`autopilot.commander.system_state`)."""
        return cmdr.system_state(self.stopping, self.live.engaged, self.pilot.ticks,
                                 self.failsafe.code, self.pilot.mode,
                                 self.actuation.escalated)  # fmt: skip

    def _send_heartbeat(self) -> None:
        choice = CONTROLLER_CHOICES.index(self.live.controller_name)
        self.gcs.heartbeat(self.system_status(), choice)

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
                self.say(cmdr.heartbeat_lost())
            self.rates.check(self.telemetry, now)

    def _vehicle_restarted(self, why: str) -> None:
        self.depth_ref.baro_recal.set()  # ArduSub calibrates its barometers again at boot
        self.say(cmdr.vehicle_restart(why))
        self.rates.renew("vehicle restart")

    def _period_mismatch(self, step_ms: int, period_ms: float) -> None:
        self.say(cmdr.period_mismatch(step_ms, period_ms))

    # --------------------------------------------------------------- status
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
                self.log.info("stats", **self.tally.counters())

    def _publish_internals(self) -> None:
        ms = int((time.monotonic() - self._t0) * 1000)
        self.gcs.named_values(ms, self.pilot.internals(self.tally.rejections()))
