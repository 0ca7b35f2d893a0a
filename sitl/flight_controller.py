"""The state of the simulated ArduSub flight controller that its message modules share.

:class:`FlightController` holds what the outgoing streams (:mod:`sitl.streams`)
read and what the incoming handlers (:mod:`sitl.handlers`) change: the
simulation, the encoders, the servo outputs, the RC override, the telemetry
schedule, the parameter table and the counters. It does no I/O of its own:
:meth:`emit` queues frames on the links the endpoint gave it, and the endpoint
(:mod:`sitl.endpoint`) owns the loops, the sockets and the routing.

One module per MAVLink message keeps each message's wire details in one place
(as PX4's ``src/modules/mavlink/streams/``); this class is the small surface
they all use.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_common.wire import Encoder
from sitl.config import SitlConfig
from sitl.scenario import Event
from sitl.sensors import Sensed

if TYPE_CHECKING:
    from sitl.fc_params import ParamTable
    from sitl.links import Link
    from sitl.streams import Stream

log = logging.getLogger("sitl.endpoint")

# Two times closer than this (s) are the same instant (frame-grid float arithmetic).
TIME_EPS_S = 1e-6
UINT16_MAX = 65535
SERVO_OUTPUTS = 16
# ArduSub's flight modes (Mode::Number, HEARTBEAT custom_mode); DO_SET_MODE takes these.
ARDUSUB_MODES = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE",
    9: "SURFACE", 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK",
}  # fmt: skip
SURFACE_MODE = 9

# Counters that mean "somebody sent us something wrong": logged once per kind, summed
# into SYS_STATUS.errors_comm.
BAD_INPUT_KINDS: tuple[str, ...] = (
    "rx_bad_crc",
    "rx_bad_prefix",
    "rx_bad_length",
    "rx_bad_data",
    "rx_truncated",
    "rx_empty",
    "rx_unknown_msgid",
    "rc_override_foreign",
    "pwm_out_of_range",
    "normalized_out_of_range",
    "nonfinite_param",
    "bad_servo_number",
    "bad_message_interval",
    "bad_param",
)

# Every counter of :attr:`FlightController.stats` (the final ``auv-sitl stats`` line).
STAT_KINDS: tuple[str, ...] = (
    "frames",
    "lockstep_timeouts",
    "rx_datagrams",
    "rx_messages",
    "rx_ignored",
    "rx_not_for_us",
    "rx_own_echo",
    "rx_dropped_link_loss",
    "frames_read_stalled",
    "rx_read_stall_deferred",
    "rx_fin_before_start",
    "tx_messages",
    "tx_nonfinite_skipped",
    "depth_targets_sent",
    "cmd_set_servo",
    "cmd_set_servo_refused",
    "param_requests",
    "param_sets",
    "ftp_requests",
    "cmd_rc_override",
    "cmd_set_actuator",
    "cmd_set_actuator_refused",
    "cmd_set_message_interval",
    "rc_override_released",
    "cmd_unsupported",
    "cmd_set_mode",
    "cmd_set_mode_refused",
    "fin_ignored_surface",
    "routed_forwarded",
    "routed_no_route",
    *BAD_INPUT_KINDS,
)


class SimulationLike(Protocol):
    """The part of :class:`sitl.simulation.Simulation` the endpoint uses (contracts.md 2)."""

    @property
    def time_s(self) -> float: ...
    @property
    def link_up(self) -> bool: ...
    @property
    def done(self) -> bool: ...
    @property
    def stats(self) -> dict[str, int]: ...
    def command_fin(self, fin_rad: float) -> None: ...
    def surface(self, ascent: tuple[float, float] | None) -> None: ...
    def advance(
        self, duration_s: float, record: Callable[[dict[str, Any]], None] | None = None
    ) -> None: ...
    def take_events(self) -> list[Event]: ...
    def sense(self) -> Sensed: ...
    def truth(self) -> dict[str, float]: ...


def clamp_int(value: float, lo: int, hi: int) -> int:
    """``value`` rounded and clamped to ``lo..hi`` (a wire integer field)."""
    return max(lo, min(hi, round(value)))


@dataclass
class RcOverride:
    """The one RC channel override the elevator listens to (ArduSub per-channel semantics)."""

    active: bool = False
    last_s: float = 0.0


class FlightController:
    """Outputs, schedule, parameters and counters of the simulated ArduSub (no I/O)."""

    def __init__(
        self,
        cfg: SitlConfig,
        sim: SimulationLike,
        links: Sequence[Link],
        streams: list[Stream],
        params: ParamTable,
    ) -> None:
        self.cfg = cfg
        self.mcfg = m = cfg.mavlink
        self.sim = sim
        self.links = links
        self.enc = Encoder(m.sysid, m.compid)
        self.gcs_enc = Encoder(m.gcs_sysid, m.gcs_compid)
        self.stats: dict[str, int] = dict.fromkeys(STAT_KINDS, 0)
        self.logged: set[str] = set()
        self.got_command = False  # lockstep: an elevator command answered this frame
        self.rc = RcOverride()
        self.fin_source = "none"  # which command form set the fin last
        self.servo_pwm = [0] * SERVO_OUTPUTS
        self.burst_depth_rate: float | None = None
        self.unix_start_us = 0
        self.streams = streams  # the telemetry schedule, SYSTEM_TIME last
        self.params = params
        # The elevator's PWM map as its SERVOn_* parameters say now (PARAM_SET changes it).
        self.pwm = params.elevator_pwm()
        self.by_id = {s.msg_id: s for s in self.streams}
        self.system_time = self.streams[-1]
        self.rc_field = f"chan{m.rc_channel}_raw"
        self.lat_e7 = round(m.home_lat_deg * 1e7)
        self.lon_e7 = round(m.home_lon_deg * 1e7)
        self.temperature_cdeg = round(m.water_temperature_degc * 100.0)
        self.battery_mv = round(m.battery_v * 1000.0)
        self.custom_mode = m.custom_mode  # HEARTBEAT custom_mode; DO_SET_MODE changes it
        # A speed_reading event: (readings sent in turn, until when); None = the surge speed.
        self.speed_lie: tuple[tuple[float, ...], float] | None = None
        self.speed_lie_index = 0
        self.ftp: Any = None  # MAVFTP server (sitl/handlers/file_transfer_protocol.py)

    # ------------------------------------------------------------------ output
    def emit(self, frame: bytes | None, only: Link | None = None) -> None:
        """Queue one packed frame on every link (or ``only``); None (nothing to send) is skipped.

        Queued frames leave in one datagram at the endpoint's next flush (end of a
        telemetry burst, or before the loop blocks again).
        """
        if frame is None:
            return
        if only is not None:
            only.queue(frame)
        else:
            for link in self.links:
                link.queue(frame)
        self.stats["tx_messages"] += 1

    def flush(self) -> None:
        """Send what every link has queued."""
        for link in self.links:
            link.flush()

    # ------------------------------------------------------------------ input helpers
    def bad(self, kind: str, detail: str) -> None:
        """Count one piece of bad input; log the first of each kind only."""
        self.stats[kind] += 1
        if kind not in self.logged:
            self.logged.add(kind)
            log.warning("bad input %s: %s (further ones are only counted)", kind, detail)

    def log_once(self, kind: str, text: str, *args: Any) -> None:
        """Log ``text`` at INFO the first time ``kind`` happens (later ones are counted)."""
        if kind not in self.logged:
            self.logged.add(kind)
            log.info(text, *args)

    def bad_input_total(self) -> int:
        stats = self.stats
        return sum(stats[k] for k in BAD_INPUT_KINDS)

    def for_us(self, target_system: int, target_component: int | None) -> bool:
        """Addressed to this flight controller (or broadcast)."""
        m = self.mcfg
        if target_system not in (0, m.sysid):
            return False
        return target_component is None or target_component in (0, m.compid)

    # ------------------------------------------------------------------ the elevator
    def apply_fin(self, fin_rad: float, source: str) -> None:
        """An elevator command; ignored (counted) in SURFACE mode, where the fin stays at trim."""
        if self.custom_mode == SURFACE_MODE:
            self.stats["fin_ignored_surface"] += 1
            return
        self.sim.command_fin(fin_rad)
        self.fin_source = source

    # ------------------------------------------------------------------ flight modes
    def set_mode(self, mode: int) -> None:
        """Enter ArduSub mode ``mode`` (a key of :data:`ARDUSUB_MODES`).

        SURFACE is the vehicle's own ascent: net buoyancy ``surface_net_buoyancy_n``, the
        propeller stopped (``surface_speed_mps``), the fin at trim and elevator commands
        ignored until another mode is set; leaving it restores the buoyancy and speed.
        Every other mode only changes what the HEARTBEAT reports.
        """
        old, self.custom_mode = self.custom_mode, mode
        if mode == SURFACE_MODE and old != SURFACE_MODE:
            self.sim.command_fin(self.pwm.pwm_to_angle(self.pwm.trim_us))
            self.fin_source = "trim"
            m = self.mcfg
            self.sim.surface((m.surface_net_buoyancy_n, m.surface_speed_mps))
        elif old == SURFACE_MODE and mode != SURFACE_MODE:
            self.sim.surface(None)
        log.info(
            "t=%.3f s: mode %s -> %s",
            self.sim.time_s,
            ARDUSUB_MODES.get(old, str(old)),
            ARDUSUB_MODES[mode],
        )

    def clamp_pwm(self, pwm_us: float, what: str) -> float:
        p = self.pwm
        if pwm_us < p.min_us or pwm_us > p.max_us:
            self.bad("pwm_out_of_range", f"{what} PWM {pwm_us:g} outside {p.min_us}..{p.max_us}")
            return float(min(p.max_us, max(p.min_us, pwm_us)))
        return pwm_us

    def release_rc(self, why: str) -> None:
        if not self.rc.active:
            return
        self.rc.active = False
        self.stats["rc_override_released"] += 1
        if self.fin_source == "rc":
            self.apply_fin(self.pwm.pwm_to_angle(self.pwm.trim_us), "trim")
        log.info("t=%.3f s: RC override %s, elevator to trim", self.sim.time_s, why)

    def check_rc_timeout(self, now_s: float) -> None:
        rc = self.rc
        if rc.active and now_s - rc.last_s >= self.mcfg.rc_override_timeout_s - TIME_EPS_S:
            self.release_rc(f"timed out ({self.mcfg.rc_override_timeout_s:g} s)")

    # ------------------------------------------------------------------ telemetry helpers
    def depth(self, sensed: Sensed | None) -> float | None:
        """Sensed depth, or None when the sensor is out (or not finite: counted, not sent)."""
        assert sensed is not None
        d = sensed.depth_m
        if d is None:
            return None
        if not math.isfinite(d):
            self.stats["tx_nonfinite_skipped"] += 1
            return None
        return d

    def depth_rate(self) -> float:
        """Depth rate for VFR_HUD.climb and GLOBAL_POSITION_INT.vz (an EKF would estimate it).

        Taken from the truth once per telemetry burst (``truth()`` builds a whole dict).
        """
        rate = self.burst_depth_rate
        if rate is None:
            rate = self.sim.truth().get("depth_rate_mps", 0.0)
            rate = rate if math.isfinite(rate) else 0.0
            self.burst_depth_rate = rate
        return rate

    def reported_speed(self, speed_mps: float) -> float:
        """The speed VFR_HUD reports: the surge speed, or the next of a ``speed_reading``
        event's lies while it lasts."""
        lie = self.speed_lie
        if lie is None:
            return speed_mps
        values, until_s = lie
        if self.sim.time_s > until_s + TIME_EPS_S:
            self.speed_lie = None
            return speed_mps
        value = values[self.speed_lie_index % len(values)]
        self.speed_lie_index += 1
        return value

    def stream_for(self, value: float) -> Stream | None:
        """The scheduled stream whose message id is ``value`` (a float command parameter)."""
        if not math.isfinite(value) or round(value) != value:
            return None
        return self.by_id.get(round(value))

    def build_now(self, stream: Stream) -> bytes | None:
        """One message of ``stream`` now, off its schedule (REQUEST_MESSAGE)."""
        sensed = self.sim.sense() if stream.needs_sense else None
        self.burst_depth_rate = None
        return stream.build(self, sensed, round(self.sim.time_s * 1000.0))


__all__ = [
    "ARDUSUB_MODES",
    "BAD_INPUT_KINDS",
    "SERVO_OUTPUTS",
    "STAT_KINDS",
    "SURFACE_MODE",
    "TIME_EPS_S",
    "UINT16_MAX",
    "FlightController",
    "RcOverride",
    "SimulationLike",
    "clamp_int",
    "mavlink",
]
