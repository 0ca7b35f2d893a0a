"""Telemetry decoding: vehicle messages -> latest validated, timestamped samples.

Only the configured vehicle's messages are used. Each quantity keeps its latest
:class:`Sample`: the SI value, whether it is valid and why not, its arrival time and its
vehicle time. A bad reading replaces the good one at once, so it is never used by mistake.
Pitch and rate come from ``ATTITUDE``, depth from ``SCALED_PRESSURE2`` (or the altitude
fallbacks) through the depth reference, the applied elevator from ``SERVO_OUTPUT_RAW``.
Sensors that lie plausibly are caught by three checks (frozen readings, the depth spike
gate, the speed gate); a vehicle restart (a heartbeat back after a loss, or a confirmed
restart of vehicle time, the clock's :class:`~autopilot.clock.Timeline` rule) asks for the
message rates again; freshness never goes negative and cannot be kept alive by forged stamps.
The rules in full: docs/service.md "Tick clocks and telemetry decoding", design §6.1, §8.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.clock import Timeline
from autopilot.config import TelemetryConfig
from autopilot.vehicle_params import DepthReference, resolve_reference
from auv_common.pressure import STANDARD_SURFACE_PA, press_hpa_to_depth
from auv_common.pwm import PwmMap

# MAVLink message ids used here (ardupilotmega/common).
MSG_SYSTEM_TIME = 2
MSG_ATTITUDE = 30
MSG_GLOBAL_POSITION_INT = 33
MSG_SERVO_OUTPUT_RAW = 36
MSG_VFR_HUD = 74
MSG_SCALED_PRESSURE2 = 137

DEPTH_MESSAGES = {
    "scaled_pressure2": ("SCALED_PRESSURE2", MSG_SCALED_PRESSURE2),
    "vfr_hud": ("VFR_HUD", MSG_VFR_HUD),
    "global_position_int": ("GLOBAL_POSITION_INT", MSG_GLOBAL_POSITION_INT),
}

PITCH_VALID_RAD = math.pi / 2 + 1e-6
# SERVO_OUTPUT_RAW beyond SERVOn_MIN/MAX by more than this is rejected (not an angle).
SERVO_SLACK_US = 50
# A sample stamped further ahead of the last SYSTEM_TIME than this is not believed.
STAMP_AHEAD_MS = 1000
# Speed gate: readings within this of the last accepted one (plus what the vehicle can
# accelerate in between) are accepted: the noise of a speed estimate.
SPEED_SLACK_MPS = 0.05


def _elapsed_s(a: Sample, b: Sample) -> float:
    """Vehicle time from ``a`` to ``b`` (arrival times without a usable vehicle time)."""
    if b.vehicle_ms >= a.vehicle_ms and b.vehicle_ms - a.vehicle_ms < 60_000:
        return (b.vehicle_ms - a.vehicle_ms) / 1000.0
    return max(0.0, b.t_rx_s - a.t_rx_s)


@dataclass(frozen=True)
class Sample:
    """One decoded reading of one quantity."""

    value: float
    t_rx_s: float
    vehicle_ms: int
    valid: bool = True
    reason: str = ""
    frame: int = 0  # SYSTEM_TIME frames received before it arrived
    boot: int = 0  # the vehicle boot (restarts seen before it arrived) its stamp belongs to


def valid_value(sample: Sample | None) -> float:
    """A sample's value if there is a valid one, else NaN (records and status streams)."""
    return sample.value if sample is not None and sample.valid else math.nan


@dataclass(frozen=True)
class Request:
    """One MAV_CMD_SET_MESSAGE_INTERVAL the service sends."""

    name: str
    msg_id: int
    interval_us: int


class Telemetry:
    """Latest samples from the vehicle, validated as they arrive."""

    def __init__(
        self,
        cfg: TelemetryConfig,
        pwm: PwmMap,
        vehicle_system: int,
        vehicle_component: int,
        on_restart: Callable[[str], None] | None = None,
        frame_s: float = 0.05,
        depth_ref: DepthReference | None = None,
        vehicle_clock: bool = False,
    ) -> None:
        self.cfg = cfg
        # The service hands its reference in (None until known: depth invalid). A
        # Telemetry built alone (tools, tests) decodes with the config's pinned values,
        # and the standard atmosphere / fresh water for what is not pinned.
        self.depth_ref: DepthReference | None = depth_ref or resolve_reference(
            cfg.surface_pa if cfg.surface_pa is not None else STANDARD_SURFACE_PA,
            cfg.spec_grav if cfg.spec_grav is not None else 1.0,
            None,
        )
        self.frame_s = frame_s  # one vehicle-clock frame (the tick period in lockstep)
        self.frames = 0  # SYSTEM_TIME frames received
        self.frame_ms: int | None = None  # time_boot_ms of the last one
        self.boot = 0  # vehicle restarts seen (the stamps of earlier boots mean nothing)
        self.pwm = pwm
        self.vehicle = (vehicle_system, vehicle_component)
        self.on_restart = on_restart
        self.depth: Sample | None = None
        self.pitch: Sample | None = None
        self.pitch_rate: Sample | None = None
        self.elevator: Sample | None = None
        # The newest SERVO_OUTPUT_RAW showing the elevator's output not driven (0, 65535 or
        # outside its PWM range; its reason says which), None once it shows an angle again:
        # the echo stream flows but carries no command (the command fate's evidence).
        self.servo_undriven: Sample | None = None
        self.speed: Sample | None = None
        # The latest raw SCALED_PRESSURE2 (hPa) and VFR_HUD depth (m, the flight controller's
        # own), each with the frames received before it: a new depth reference is checked
        # against the second (autopilot.service, docs/inputs.md).
        self.press_hpa: tuple[float, int] | None = None
        self.fc_depth_m: tuple[float, int] | None = None
        self.vehicle_ms: int | None = None  # latest vehicle time_boot_ms seen
        self.last_rx_s: dict[str, float] = {}
        self.step_ms: dict[str, int] = {}  # last vehicle-time step between two of each kind
        self._stamp_ms: dict[str, int] = {}
        self.heartbeat_rx_s: float | None = None
        self.heartbeat_lost = False
        self.rejected: Counter[str] = Counter()
        self._depth_type = DEPTH_MESSAGES[cfg.depth_source][0]
        # The vehicle's time the restart check follows (see the module docstring).
        self._time_kind = "SYSTEM_TIME" if vehicle_clock else "ATTITUDE"
        period_ms = frame_s * 1000.0 if vehicle_clock else 1000.0 / cfg.attitude_hz
        self._timeline = Timeline(period_ms)
        self._repeats: dict[str, tuple[float, int]] = {}  # quantity -> (last value, run)
        self._outliers: list[Sample] = []  # depth readings held back by the spike gate
        self._speed_ok: Sample | None = None  # the last speed reading the gate accepted
        self._speed_outliers: list[Sample] = []  # speed readings beyond the gate

    # ------------------------------------------------------------ requests
    def requests(self, tick_hz: float, vehicle_clock: bool) -> list[Request]:
        """The message intervals this configuration needs from the vehicle."""
        cfg = self.cfg

        def us(hz: float) -> int:
            return max(1, round(1e6 / hz))

        name, msg_id = DEPTH_MESSAGES[cfg.depth_source]
        out = [
            Request("ATTITUDE", MSG_ATTITUDE, us(cfg.attitude_hz)),
            Request(name, msg_id, us(cfg.depth_hz)),
        ]
        if cfg.servo_hz > 0 and cfg.feedback_servo > 0:
            out.append(Request("SERVO_OUTPUT_RAW", MSG_SERVO_OUTPUT_RAW, us(cfg.servo_hz)))
        if cfg.speed_source.startswith("vfr_hud") and cfg.depth_source != "vfr_hud":
            out.append(Request("VFR_HUD", MSG_VFR_HUD, us(cfg.depth_hz)))
        if vehicle_clock:
            out.append(Request("SYSTEM_TIME", MSG_SYSTEM_TIME, us(tick_hz)))
        return out

    def missing(self, requests: list[Request], now_s: float, grace_s: float) -> list[str]:
        """Requested messages not heard for ``grace_s``, or arriving at well under the
        requested rate in vehicle time (the request was lost or forgotten): ask again."""
        out = []
        for req in requests:
            t = self.last_rx_s.get(req.name)
            step_ms = self.step_ms.get(req.name)
            if t is None or now_s - t > max(grace_s, 3 * req.interval_us * 1e-6):
                out.append(req.name)
            elif step_ms is not None and step_ms > 2.5 * req.interval_us / 1000.0:
                out.append(f"{req.name}(slow)")
        return out

    # -------------------------------------------------------------- decode
    def is_vehicle(self, msg: Any) -> bool:
        """Whether ``msg`` comes from the configured flight controller."""
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.vehicle

    def handle(self, msg: Any, t_rx_s: float) -> None:
        """Decode one message from the vehicle (others are ignored here)."""
        if self.is_vehicle(msg):
            self.handle_vehicle(msg, msg.get_type(), t_rx_s)

    def handle_vehicle(self, msg: Any, kind: str, t_rx_s: float) -> None:
        """:meth:`handle` for a message already known to come from the vehicle, of type
        ``kind`` (the service's dispatch has checked both: no second look per message)."""
        self.last_rx_s[kind] = t_rx_s
        if kind == "HEARTBEAT":
            self._heartbeat(t_rx_s)
            return
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            boot_ms = int(boot_ms)
            if kind != "SYSTEM_TIME" and self._ahead(boot_ms):
                boot_ms = None  # not believed: stamped with the clock's time instead
        if boot_ms is not None:
            if kind == self._time_kind and not self._follow_time(boot_ms, t_rx_s):
                # a time the vehicle's timeline holds (replayed, reordered, forged, or the
                # first of a restart): neither its time nor its values are used
                self.rejected["time_held"] += 1
                return
            self.vehicle_ms = boot_ms
        if kind == "SYSTEM_TIME":
            self.frames += 1
            self.frame_ms = self.vehicle_ms
        stamp = boot_ms if boot_ms is not None else (self.vehicle_ms or 0)
        prev = self._stamp_ms.get(kind)
        if prev is not None and stamp > prev:
            self.step_ms[kind] = stamp - prev
        self._stamp_ms[kind] = stamp
        if kind == "ATTITUDE":
            lim_p = PITCH_VALID_RAD
            self.pitch = self._sample(msg.pitch, t_rx_s, stamp, -lim_p, lim_p, "pitch")
            lim = self.cfg.pitch_rate_valid_radps
            self.pitch_rate = self._sample(msg.pitchspeed, t_rx_s, stamp, -lim, lim, "pitch_rate")
        elif kind == "SERVO_OUTPUT_RAW":
            self._servo(msg, t_rx_s, stamp)
        elif kind == "SCALED_PRESSURE2":
            self.press_hpa = (float(msg.press_abs), self.frames)
        if kind == "VFR_HUD":  # the flight controller's own depth: the reference's cross-check
            self.fc_depth_m = (-float(msg.alt), self.frames)
        if kind == self._depth_type:
            raw = self._depth(msg, t_rx_s, stamp)
            depth = self._gate_depth(raw) if raw is not None else None
            if depth is not None:
                self.depth = depth
        if kind == "VFR_HUD" and self.cfg.speed_source.startswith("vfr_hud"):
            # no frozen check: a speed loop holds the speed, steady readings are genuine
            raw = msg.airspeed if self.cfg.speed_source == "vfr_hud_airspeed" else msg.groundspeed
            s = self._sample(raw, t_rx_s, stamp, 0.0, self.cfg.speed_valid_max_mps)
            self.speed = self._gate_speed(s)

    def _ahead(self, boot_ms: int) -> bool:
        """A stamp too far ahead of the vehicle clock (counted ``stamp_ahead``)."""
        if self.frame_ms is None or boot_ms <= self.frame_ms + STAMP_AHEAD_MS:
            return False
        self.rejected["stamp_ahead"] += 1
        return True

    def age_s(
        self, s: Sample, now_s: float, now_vehicle_ms: int | None, vehicle_clock: bool
    ) -> float:
        """How old ``s`` is (module docstring, "Freshness"); never negative."""
        if not vehicle_clock or now_vehicle_ms is None:
            return max(0.0, now_s - s.t_rx_s)
        # Samples of the current frame arrive before its SYSTEM_TIME: they are 0 frames old.
        frames_age = max(0, self.frames - s.frame - 1) * self.frame_s
        stamp_age = 0.0
        if s.boot == self.boot and s.vehicle_ms <= now_vehicle_ms:
            stamp_age = (now_vehicle_ms - s.vehicle_ms) / 1000.0
        return max(frames_age, stamp_age)

    def _sample(
        self, value: float, t_rx: float, stamp: int, lo: float, hi: float, name: str = ""
    ) -> Sample:
        v = float(value)
        frame, boot = self.frames, self.boot
        if not math.isfinite(v):
            self.rejected["non_finite"] += 1
            return Sample(v, t_rx, stamp, False, "non-finite", frame, boot)
        if not lo <= v <= hi:
            self.rejected["out_of_range"] += 1
            return Sample(v, t_rx, stamp, False, f"out of range ({v:.3g})", frame, boot)
        if name and self.cfg.frozen_samples > 0:
            last, run = self._repeats.get(name, (math.nan, 0))
            run = run + 1 if v == last else 1
            self._repeats[name] = (v, run)
            if run >= self.cfg.frozen_samples:
                self.rejected[f"frozen_{name}"] += 1
                text = f"frozen ({run} identical readings)"
                return Sample(v, t_rx, stamp, False, text, frame, boot)
        return Sample(v, t_rx, stamp, True, "", frame, boot)

    def _gate_depth(self, s: Sample) -> Sample | None:
        """The spike gate (module docstring): the sample to use, or None to keep the last."""
        cfg = self.cfg
        ref = self.depth
        if cfg.depth_spike_m <= 0.0 or not s.valid or ref is None or not ref.valid:
            self._outliers.clear()
            return s
        if s.vehicle_ms >= ref.vehicle_ms and s.vehicle_ms - ref.vehicle_ms < 60_000:
            dt = (s.vehicle_ms - ref.vehicle_ms) / 1000.0
        else:  # no usable vehicle time (or a reboot): arrival times
            dt = max(0.0, s.t_rx_s - ref.t_rx_s)
        gate = cfg.depth_spike_m + cfg.depth_rate_max_mps * dt
        if abs(s.value - ref.value) <= gate:
            self._outliers.clear()
            return s
        out = self._outliers
        if out and abs(s.value - out[-1].value) > cfg.depth_spike_m:
            out.clear()  # outliers that disagree with each other: no step
        out.append(s)
        if len(out) >= cfg.depth_spike_confirm:
            out.clear()
            self.rejected["depth_step_accepted"] += 1
            return s
        self.rejected["depth_spike"] += 1
        return None

    def _gate_speed(self, s: Sample) -> Sample:
        """The speed gate (module docstring): ``s``, or ``s`` made invalid (``speed_jump``)
        when it is further from the last accepted reading than the vehicle can accelerate."""
        cfg = self.cfg
        ref = self._speed_ok
        if not s.valid:
            return s
        if ref is None:
            self._speed_ok = s
            return s
        dt = _elapsed_s(ref, s)
        if abs(s.value - ref.value) <= SPEED_SLACK_MPS + cfg.speed_accel_max_mps2 * dt:
            self._speed_outliers.clear()
            self._speed_ok = s
            return s
        out = self._speed_outliers
        if out:
            gap = SPEED_SLACK_MPS + cfg.speed_accel_max_mps2 * _elapsed_s(out[-1], s)
            if abs(s.value - out[-1].value) > gap:
                out.clear()  # readings that disagree with each other: no step
        out.append(s)
        if len(out) >= cfg.speed_jump_confirm:
            out.clear()
            self.rejected["speed_step_accepted"] += 1
            self._speed_ok = s
            return s
        self.rejected["speed_jump"] += 1
        why = (
            f"jump from {ref.value:.2f} m/s in {dt:.2f}s (beyond "
            f"{cfg.speed_accel_max_mps2:g} m/s^2)"
        )
        return Sample(s.value, s.t_rx_s, s.vehicle_ms, False, why, s.frame, s.boot)

    def _depth(self, msg: Any, t_rx: float, stamp: int) -> Sample | None:
        cfg = self.cfg
        if self._depth_type == "SCALED_PRESSURE2":
            ref = self.depth_ref
            if ref is None:  # no depth yet (not a rejection: the reading is fine)
                return None
            depth = press_hpa_to_depth(float(msg.press_abs), ref.surface_pa, ref.spec_grav)
        elif self._depth_type == "VFR_HUD":
            depth = -float(msg.alt)
        else:
            depth = -float(msg.relative_alt) / 1000.0
        lo, hi = cfg.depth_valid_min_m, cfg.depth_valid_max_m
        return self._sample(depth, t_rx, stamp, lo, hi, "depth")

    def _servo(self, msg: Any, t_rx: float, stamp: int) -> None:
        n = self.cfg.feedback_servo
        if n <= 0:
            return
        port = int(getattr(msg, "port", 0))
        index = n - 8 * port
        if not 1 <= index <= 16:
            return
        pwm = getattr(msg, f"servo{index}_raw", 0)
        if pwm in (0, 65535) or pwm is None:
            self.rejected["servo_unset"] += 1
            self._undriven(pwm, f"servo{n} reads {pwm} (not driven)", t_rx, stamp)
            return
        lo, hi = self.pwm.min_us - SERVO_SLACK_US, self.pwm.max_us + SERVO_SLACK_US
        if not lo <= pwm <= hi:  # no servo reports that: not an elevator angle to regress on
            self.rejected["servo_out_of_range"] += 1
            self._undriven(pwm, f"servo{n} reads {pwm} (outside {lo}..{hi} us)", t_rx, stamp)
            return
        self.servo_undriven = None
        angle = self.pwm.pwm_to_angle(float(pwm))
        self.elevator = Sample(angle, t_rx, stamp, frame=self.frames, boot=self.boot)

    def _undriven(self, pwm: Any, why: str, t_rx: float, stamp: int) -> None:
        raw = float(pwm) if pwm is not None else 0.0
        self.servo_undriven = Sample(raw, t_rx, stamp, False, why, self.frames, self.boot)

    def _follow_time(self, boot_ms: int, t_rx_s: float) -> bool:
        """Feed the vehicle's time stream to its timeline: False when it holds the time;
        a confirmed time going back is a restart."""
        line = self._timeline
        last = line.last_ms
        verdict = line.feed(boot_ms, t_rx_s)
        if verdict == "back":
            self._restart(f"vehicle time went back {last} -> {boot_ms} ms")
        return verdict != "held"

    def _heartbeat(self, t_rx_s: float) -> None:
        if self.heartbeat_lost:
            gap = t_rx_s - (self.heartbeat_rx_s or t_rx_s)
            self.heartbeat_lost = False
            self._timeline = Timeline(self._timeline.period_ms)  # the new boot's, from its next
            self._restart(f"vehicle heartbeat back after {gap:.1f} s")
        self.heartbeat_rx_s = t_rx_s

    def check_heartbeat(self, now_s: float) -> bool:
        """Mark the heartbeat lost after ``heartbeat_loss_s``; True when it just got lost."""
        if self.heartbeat_rx_s is None or self.heartbeat_lost:
            return False
        if now_s - self.heartbeat_rx_s > self.cfg.heartbeat_loss_s:
            self.heartbeat_lost = True
            return True
        return False

    def _restart(self, why: str) -> None:
        self.boot += 1
        self.rejected["vehicle_restart"] += 1
        if self.on_restart is not None:
            self.on_restart(why)
