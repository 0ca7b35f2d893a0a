"""The SITL's MAVLink side: a simulated ArduSub flight controller on UDP.

It wraps a pure :class:`sitl.simulation.Simulation` (docs/contracts.md section 2) and
speaks MAVLink 2 (``ardupilotmega``) as design §6 and docs/contracts.md sections 3-4 fix
it: ArduSub's telemetry at its own rates (a dropped-out sensor's messages not sent), the
three elevator command forms, real time or lockstep (each frame the GCS messages due, the
due telemetry, then SYSTEM_TIME; then a wait for one elevator command and one frame period
of physics), and bad input ignored or clamped, counted in :attr:`Endpoint.stats` and
logged once per kind (design §8). The scenario clock starts at the first valid message on
the listen link, so nothing is lost while the service starts.

This module is the loop only: each outgoing message is packed in :mod:`sitl.streams`,
each incoming one handled in :mod:`sitl.handlers`, and the state they share is
:class:`sitl.flight_controller.FlightController` (docs/sitl-mavlink.md).
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from auv_common.wire import decode_datagram
from sitl.config import SitlConfig
from sitl.fc_params import ParamError, ParamTable
from sitl.flight_controller import (
    BAD_INPUT_KINDS,
    TIME_EPS_S,
    FlightController,
    SimulationLike,
    mavlink,
)
from sitl.handlers import MESSAGE_HANDLERS
from sitl.links import Link
from sitl.routing import Router
from sitl.scenario import Event
from sitl.sensors import Sensed
from sitl.streams import heartbeat, param_value, scheduled_streams, set_position_target_local_ned

log = logging.getLogger("sitl.endpoint")
_FIN_COMMANDS = frozenset((mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_CMD_DO_SET_ACTUATOR))

__all__ = ["BAD_INPUT_KINDS", "Endpoint", "Options", "SimulationLike"]


@dataclass
class Options:
    """How one run is driven (from the CLI): clock mode and end time."""

    lockstep: bool = False
    duration_s: float | None = None
    record: Callable[[dict[str, Any]], None] | None = None
    # Monotonic wall clock; a parameter so tests could drive it (the loops only read it).
    clock: Callable[[], float] = time.monotonic


class Endpoint:
    """A simulated ArduSub flight controller: one :class:`Simulation` behind MAVLink links."""

    def __init__(
        self,
        cfg: SitlConfig,
        sim: SimulationLike,
        listen: Link,
        outs: Sequence[Link] = (),
        options: Options | None = None,
    ) -> None:
        self.cfg = cfg
        self.mcfg = cfg.mavlink
        self.sim = sim
        self.listen = listen
        self.links: list[Link] = [listen, *outs]
        self.opt = options or Options()
        self.fc = FlightController(
            cfg, sim, self.links, scheduled_streams(cfg.mavlink.rates), ParamTable(cfg)
        )
        self.stats = self.fc.stats
        self._parser = self._new_parser()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._readers: list[Any] = [*self.links, self._wake_r]
        self._stop = False
        self.started = False
        self._running = False  # the loop has begun (lockstep: frame 0 is on its way)
        self._pending_targets: list[Event] = []
        # Forwarding between links, as ArduPilot's routing (one link: nothing to forward).
        self.router: Router[Link] | None = (
            Router(self.mcfg.sysid, self.mcfg.compid, self.links) if len(self.links) > 1 else None
        )
        self._wall_t0: float | None = None  # real-time mode: wall time of the scenario start
        self._stall_until_s = -1.0  # a read_stall event: nothing is handled before this time
        self._unread: list[tuple[Any, Link]] = []  # what arrived during it, handled after

    # ------------------------------------------------------------------ public
    def request_stop(self) -> None:
        """Make :meth:`run` return soon; safe to call from a signal handler."""
        self._stop = True
        with contextlib.suppress(OSError):  # full or closed: the loop sees the flag anyway
            self._wake_w.send(b"\0")

    def run(self) -> dict[str, int]:
        """Wait for the first peer, run the scenario to its end (or a stop), return the stats."""
        if self._wait_for_start():
            self._running = True
            self.fc.unix_start_us = int(time.time() * 1e6)
            if self.opt.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
            self.fc.flush()
        return self.final_stats()

    def final_stats(self) -> dict[str, int]:
        """Endpoint counters plus the simulation's (prefixed ``sim_``) and link send errors."""
        out = dict(self.stats)
        out["tx_send_errors"] = sum(link.send_errors for link in self.links)
        for k, v in self.sim.stats.items():
            out[f"sim_{k}"] = v
        out["sim_time_ms"] = round(self.sim.time_s * 1000.0)
        return out

    def close(self) -> None:
        """Close the sockets this endpoint owns (its links and its wake-up pair)."""
        for link in self.links:
            link.close()
        self._wake_r.close()
        self._wake_w.close()

    # ------------------------------------------------------------------ loops
    def _wait_for_start(self) -> bool:
        """Heartbeat to the --out links until a valid message arrives on the listen link."""
        clock = self.opt.clock
        fc = self.fc
        next_hb = clock()
        while not self._stop and not self.started:
            now = clock()
            if now >= next_hb:
                fc.emit(heartbeat.build(fc, None, 0))
                fc.flush()
                next_hb = now + self.mcfg.idle_heartbeat_s
            self._select(max(0.0, next_hb - clock()))
        return self.started and not self._stop

    def _run_lockstep(self) -> None:
        """Frames of SYSTEM_TIME-terminated telemetry, each answered by one command."""
        sim = self.sim
        fc = self.fc
        period_s = self.mcfg.frame_period_s
        timeout_s = self.mcfg.lockstep_timeout_s
        spin_s = self.mcfg.lockstep_spin_s
        clock = self.opt.clock
        record = self.opt.record
        stats = self.stats
        while not self._stop:
            now_s = sim.time_s
            self._collect_events()
            if self._finished(now_s):
                break
            self._read_backlog()
            fc.check_rc_timeout(now_s)
            if sim.link_up:
                self._send_targets(now_s)
                self._send_due(now_s, lockstep=True)
                if not self._reading:
                    stats["frames_read_stalled"] += 1
                fc.got_command = False
                start = clock()
                deadline = start + timeout_s
                spin_until = start + spin_s
                while not fc.got_command and not self._stop:
                    now = clock()
                    remaining = deadline - now
                    if remaining <= 0.0:
                        stats["lockstep_timeouts"] += 1
                        break
                    # Poll briefly before blocking: the answer usually comes within tens of
                    # microseconds, and waking a blocked process costs about as much again.
                    self._select(0.0 if now < spin_until else remaining)
                if self._stop:
                    break
            else:
                self._drain_discard()
            stats["frames"] += 1
            sim.advance(period_s, record)

    def _run_realtime(self) -> None:
        """The simulation follows the wall clock; each message goes out when it is due."""
        sim = self.sim
        fc = self.fc
        clock = self.opt.clock
        t0 = self._wall_t0 = clock()
        max_sleep_s = self.mcfg.frame_period_s
        while not self._stop:
            self._advance_to_wall()
            now_s = sim.time_s
            self._collect_events()
            if self._finished(now_s):
                break
            self._read_backlog()
            fc.check_rc_timeout(now_s)
            if sim.link_up:
                self._send_targets(now_s)
                self._send_due(now_s, lockstep=False)
            next_s = min(
                (s.next_due_s for s in fc.streams if s.interval_s is not None),
                default=now_s + max_sleep_s,
            )
            next_s = min(next_s, now_s + max_sleep_s)
            self._select(max(0.0, t0 + next_s - clock()))

    def _advance_to_wall(self) -> None:
        """Real time: integrate whole physics steps up to the wall clock (no-op in lockstep)."""
        if self._wall_t0 is None:
            return
        sim = self.sim
        phys_dt_s = 1.0 / self.cfg.plant.physics_hz
        lag_s = (self.opt.clock() - self._wall_t0) - sim.time_s
        steps = int(lag_s / phys_dt_s + TIME_EPS_S)
        if steps > 0:
            sim.advance(steps * phys_dt_s, self.opt.record)

    def _finished(self, now_s: float) -> bool:
        d = self.opt.duration_s
        return self.sim.done or (d is not None and now_s >= d - TIME_EPS_S)

    @property
    def _reading(self) -> bool:
        """False during a read_stall event: what is sent to us waits unhandled."""
        return self.sim.time_s >= self._stall_until_s - TIME_EPS_S

    def _read_backlog(self) -> None:
        """After a read_stall: everything that waited is handled now, in its order (a
        UART's backlog read at once: the last fin command wins, each is answered)."""
        if not self._unread or not self._reading:
            return
        unread, self._unread = self._unread, []
        log.info("read stall over: %d messages handled", len(unread))
        for msg, link in unread:
            handler = MESSAGE_HANDLERS.get(msg.get_type())
            if handler is not None:
                handler(self.fc, msg, link)
        self.fc.flush()

    def _select(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and handle all that are pending."""
        try:
            ready, _, _ = select.select(self._readers, [], [], timeout_s)
        except InterruptedError:  # pragma: no cover - PEP 475 retries, kept for safety
            return
        if ready and self.started:
            self._advance_to_wall()  # real time: a command acts at its arrival time
        for r in ready:
            if r is self._wake_r:
                with contextlib.suppress(OSError):
                    self._wake_r.recv(64)
                continue
            if self.started and not self.sim.link_up:
                self._drain_link_discard(r)
            else:
                self._drain(r)
        # Replies (acks) go out before the loop blocks again; the ack of the command that
        # ends a lockstep wait rides in the next frame's datagram instead.
        if not (self.opt.lockstep and self.fc.got_command):
            self.fc.flush()

    def _drain(self, link: Link) -> None:
        on_datagram = self._on_stream if link.stream else self._on_datagram
        while True:
            got = link.recv()
            if got is None:
                return
            on_datagram(got[0], got[1], link)

    def _drain_link_discard(self, link: Link) -> None:
        while link.recv() is not None:
            self.stats["rx_dropped_link_loss"] += 1

    def _drain_discard(self) -> None:
        """During a link loss the vehicle reads nothing: whatever arrived is lost."""
        for link in self.links:
            self._drain_link_discard(link)
        with contextlib.suppress(OSError):
            self._wake_r.recv(64)

    # ------------------------------------------------------------------ telemetry out
    def _send_due(self, now_s: float, lockstep: bool) -> None:
        """Every message whose interval is due at ``now_s`` (served at most once per call)."""
        fc = self.fc
        sensed: Sensed | None = None
        fc.burst_depth_rate = None
        boot_ms = round(now_s * 1000.0)
        due_limit = now_s + TIME_EPS_S
        last = fc.system_time
        emit = fc.emit
        for s in fc.streams:
            interval = s.interval_s
            due = interval is not None and s.next_due_s <= due_limit
            if due:
                nxt = s.next_due_s + interval  # type: ignore[operator]
                s.next_due_s = nxt if nxt > due_limit else now_s + interval  # type: ignore[operator]
            elif not (lockstep and s is last):
                continue
            if s.needs_sense and sensed is None:
                sensed = self.sim.sense()
            emit(s.build(fc, sensed, boot_ms))
        fc.flush()

    def _send_targets(self, now_s: float) -> None:
        """Scenario depth targets, sent as a ground station would (contracts.md 3)."""
        if not self._pending_targets:
            return
        fc = self.fc
        boot_ms = round(now_s * 1000.0)
        for ev in self._pending_targets:
            depth_m = float(ev.params["depth_m"])
            frame = set_position_target_local_ned.build(fc, boot_ms, depth_m)
            fc.flush()
            fc.emit(frame)
            fc.flush()
            self.stats["depth_targets_sent"] += 1
            log.info("t=%.3f s: depth target %.3f m sent", now_s, ev.params["depth_m"])
        self._pending_targets.clear()

    def _collect_events(self) -> None:
        for ev in self.sim.take_events():
            if ev.kind == "depth_target":
                self._pending_targets.append(ev)
                continue
            if ev.kind in ("fc_param", "speed_reading"):
                self._flight_controller_lie(ev)
                continue
            log.info("t=%.3f s: %s %s", ev.time_s, ev.kind, dict(ev.params))
            if ev.kind == "read_stall":
                end_s = ev.time_s + float(ev.params["duration_s"])
                self._stall_until_s = max(self._stall_until_s, end_s)
            elif ev.kind == "servo_function":
                name = f"SERVO{int(ev.params['servo'])}_FUNCTION"
                try:  # as a ground station's PARAM_SET would
                    self.fc.params.set(name, float(ev.params["function"]))
                except ParamError as exc:
                    log.warning("servo_function: %s", exc)

    def _flight_controller_lie(self, ev: Event) -> None:
        """A scenario's ``fc_param`` (report a parameter as told, broadcast it once) or
        ``speed_reading`` (VFR_HUD reports the given speeds in turn)."""
        fc = self.fc
        a = ev.params
        log.info("t=%.3f s: %s %s", ev.time_s, ev.kind, dict(a))
        if ev.kind == "speed_reading":
            lasts = a.get("duration_s")
            until = math.inf if lasts is None else ev.time_s + lasts
            fc.speed_lie = (tuple(a["values_mps"]), until)
            fc.speed_lie_index = 0
            return
        name = a["name"]
        if fc.params.get(name) is None:
            log.warning("fc_param: no parameter %r in the table", name)
            return
        kind = a.get("param_type", "own")
        ptype = None if kind == "own" else getattr(mavlink, f"MAV_PARAM_TYPE_{kind.upper()}")
        fc.params.report(name, float(a["value"]), ptype)
        fc.emit(param_value.build(fc, name))
        fc.flush()

    # ------------------------------------------------------------------ input
    def _new_parser(self) -> Any:
        parser = mavlink.MAVLink(None, self.mcfg.sysid, self.mcfg.compid)
        parser.robust_parsing = True
        return parser

    def _on_datagram(self, data: bytes, addr: tuple[str, int], link: Link) -> None:
        """Parse one datagram on its own (a truncated one cannot spoil the next)."""
        self.stats["rx_datagrams"] += 1
        bad = self.fc.bad
        if not data:
            bad("rx_empty", f"empty datagram from {addr}")
            return
        parser = self._parser
        try:
            msgs = decode_datagram(parser, data)
        except Exception as exc:  # pymavlink may still raise on exotic garbage
            bad("rx_bad_data", f"{len(data)} bytes from {addr}: {exc}")
            self._parser = self._new_parser()
            return
        if parser.buf_len() > 0:
            bad("rx_truncated", f"datagram from {addr} ends inside a frame")
            self._parser = self._new_parser()
        if not msgs:
            return
        for msg in msgs:
            self._on_message(msg, addr, link)

    def _on_stream(self, data: bytes, addr: tuple[str, int], link: Link) -> None:
        """Bytes of a stream link (pty): its own parser keeps a frame split across reads."""
        self.stats["rx_datagrams"] += 1
        try:
            msgs = link.parser.parse_buffer(data)  # type: ignore[union-attr]
        except Exception as exc:  # pymavlink may still raise on exotic garbage
            self.fc.bad("rx_bad_data", f"{len(data)} bytes from the pty: {exc}")
            link.parser.buf = bytearray()  # type: ignore[union-attr]
            link.parser.buf_index = 0  # type: ignore[union-attr]
            return
        for msg in msgs or ():
            self._on_message(msg, addr, link)

    def _on_message(self, msg: Any, addr: tuple[str, int], link: Link) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(msg.reason)
            if "CRC" in reason:
                kind = "rx_bad_crc"
            elif "prefix" in reason:
                kind = "rx_bad_prefix"
            elif "length" in reason:
                kind = "rx_bad_length"
            else:
                kind = "rx_bad_data"
            self.fc.bad(kind, f"from {addr}: {reason}")
            return
        if mtype.startswith("UNKNOWN_"):
            self.fc.bad("rx_unknown_msgid", f"message id {mtype[8:]} from {addr}")
            return
        stats = self.stats
        stats["rx_messages"] += 1
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src_sys == self.mcfg.sysid and src_comp == self.mcfg.compid:
            stats["rx_own_echo"] += 1  # our own telemetry routed back (e.g. by a router)
            return
        link.learn(addr)
        if link.primary and not self.started:
            self.started = True
            log.info("first message (%s) from %s:%d: scenario clock started", mtype, *addr)
        router = self.router
        if router is not None and not self._forward(router, msg, link):
            return
        handler = MESSAGE_HANDLERS.get(mtype)
        if handler is None:
            stats["rx_ignored"] += 1
            return
        fin = mtype == "RC_CHANNELS_OVERRIDE" or (
            mtype == "COMMAND_LONG" and msg.command in _FIN_COMMANDS
        )
        if fin and self.opt.lockstep and not self._running:
            # before frame 0 vehicle time has not begun: a command answers no frame, and
            # acting on it would make frame 0 depend on what reached us first (discarded)
            stats["rx_fin_before_start"] += 1
            return
        if self.started and not self._reading:  # read_stall: it waits, unhandled
            self._unread.append((msg, link))
            stats["rx_read_stall_deferred"] += 1
            # lockstep pacing only (the frame's command has arrived); it acts after the stall
            if fin:
                self.fc.got_command = True
            return
        handler(self.fc, msg, link)

    def _forward(self, router: Router[Link], msg: Any, link: Link) -> bool:
        """Resend ``msg`` where the router says; True when the vehicle should handle it too."""
        decision = router.route(
            link,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            getattr(msg, "target_system", None),
            getattr(msg, "target_component", None),
        )
        if decision.forward:
            frame = bytes(msg.get_msgbuf())
            for out in decision.forward:
                out.queue(frame)
            self.stats["routed_forwarded"] += 1
        elif not decision.local:
            self.stats["routed_no_route"] += 1
        return decision.local
