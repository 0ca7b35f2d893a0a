"""Service configuration: one frozen, typed object loaded once from YAML.

Every setting is declared with :func:`auv_common.settings.param` (default, bounds,
unit, doc), so ``autopilot check-config`` and the service reject a bad file with
every problem named by file, key and bound, and unknown keys are errors. The
control core's own settings are nested unchanged under ``control:``; their
defaults live in :mod:`autopilot.control.config`, not here. A section read by one part
only is declared beside it (``record:`` in :mod:`autopilot.record`, ``authority:`` in
:mod:`autopilot.authority_action`) and each part is handed its own section.

Cross-field rules that a single declaration cannot express (telemetry requested
at least at the tick rate, the safe position inside the stern-plane limit) are
checked by :func:`check` and reported the same way, naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.authority_action import AuthorityActionConfig
from autopilot.control.config import ControlConfig
from autopilot.record import RecordConfig
from auv_common.pwm import PwmMap
from auv_common.settings import ConfigError, Problem, build, load_yaml, param, section

DEPTH_SOURCES = ("scaled_pressure2", "vfr_hud", "global_position_int")
OUTPUT_FORMS = ("servo", "rc_override", "actuator")
SPEED_SOURCES = ("config", "vfr_hud", "vfr_hud_airspeed")
# Plausible absolute pressure at the surface (telemetry.surface_pa's bounds and the surface
# calibration's acceptance range): sea-level weather extremes and lakes up to ~1,800 m.
SURFACE_PA_RANGE = (80000.0, 120000.0)
# Plausible water specific gravity (telemetry.spec_grav's bounds and BARO_SPEC_GRAV's): fresh
# water 1.000, the saltiest open sea 1.03, the Dead Sea 1.24 is not a place for this vehicle.
SPEC_GRAV_RANGE = (0.9, 1.1)


@dataclass(frozen=True)
class LinkConfig:
    """Where the vehicle is and who we are on the MAVLink network."""

    connect: str = param(
        "udpout:127.0.0.1:14560",
        doc="pymavlink-style connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT, or a serial device (/dev/ttyAMA0 or /dev/ttyAMA0,BAUD)",
    )
    baud: int = param(115200, lo=1200, hi=4_000_000, unit="baud", doc="serial baud rate")
    source_system: int = param(1, lo=1, hi=255, doc="our MAVLink system id (the vehicle's)")
    source_component: int = param(
        191, lo=1, hi=255, doc="our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)"
    )
    vehicle_system: int = param(1, lo=1, hi=255, doc="flight controller system id")
    vehicle_component: int = param(1, lo=1, hi=255, doc="flight controller component id")
    allowed_sysids: tuple[int, ...] = param(
        (),
        lo=1,
        hi=255,
        doc="system ids whose requests (targets, parameters, COMMAND_LONG) are answered and "
        "obeyed; others get no answer at all; empty = any",
    )
    signing_key_file: str | None = param(
        None,
        doc="MAVLink 2 signing on: file with the secret key, a one-line passphrase (key = "
        "SHA-256 of it, as MAVProxy 'signing setup'), 64 hex characters or 32 raw bytes; "
        "must not be world-readable or group/world-writable (the service refuses to start)",
    )
    accept_unsigned_telemetry: bool = param(
        False,
        doc="with signing on: also use unsigned messages from the vehicle (a flight controller "
        "that does not sign, e.g. auv-sitl); GCS requests must be signed regardless; "
        "refused with a udpin connection (the reply address is only learned from signed "
        "frames: use udpout)",
    )
    signing_state_file: str | None = param(
        None,
        doc="with signing on: file keeping the outgoing signing timestamp across restarts "
        "(needed on a computer without a real-time clock), e.g. /var/lib/autopilot/signing-ts",
    )


@dataclass(frozen=True)
class DebugConfig:
    """Test hooks, off by default; not parameters (no PARAM_SET reaches them)."""

    stall_tick_after_s: float | None = param(
        None,
        lo=0.0,
        hi=1e6,
        unit="s",
        doc="TEST HOOK: this long after start the tick task stops for good while the rest of "
        "the process runs on (watchdog tests); null = never",
    )


@dataclass(frozen=True)
class TelemetryConfig:
    """Which vehicle messages feed the controller, how they are decoded and requested."""

    depth_source: str = param(
        "scaled_pressure2",
        choices=DEPTH_SOURCES,
        doc="depth from SCALED_PRESSURE2.press_abs (Bar30), VFR_HUD.alt or "
        "GLOBAL_POSITION_INT.relative_alt",
    )
    surface_pa: float | None = param(
        None,
        lo=SURFACE_PA_RANGE[0],
        hi=SURFACE_PA_RANGE[1],
        unit="Pa",
        doc="pressure at the surface (depth 0) for scaled_pressure2: null = the flight "
        "controller's BARO2_GND_PRESS, read at start and after its barometer calibration "
        "(a surface calibration at start where it has none); a number pins it",
    )
    spec_grav: float | None = param(
        None,
        lo=SPEC_GRAV_RANGE[0],
        hi=SPEC_GRAV_RANGE[1],
        unit="1",
        doc="water specific gravity: null = the flight controller's BARO_SPEC_GRAV (1.0, "
        "ArduSub's default, where it has none); a number pins it",
    )
    fc_params_timeout_s: float = param(
        1.0,
        lo=0.1,
        hi=30.0,
        unit="s",
        doc="wait for the flight controller's PARAM_VALUE answers (servo mapping, depth "
        "reference) this long per attempt",
    )
    fc_params_attempts: int = param(
        3,
        lo=1,
        hi=100,
        doc="PARAM_REQUEST_READ attempts before the flight controller is "
        "taken to have no such parameters",
    )
    surface_cal_samples: int = param(
        50,
        lo=1,
        hi=100_000,
        doc="surface calibration (no BARO2_GND_PRESS from the flight controller): this many "
        "SCALED_PRESSURE2 readings in a row, averaged, with the vehicle at the surface",
    )
    surface_cal_spread_m: float = param(
        0.1,
        lo=0.001,
        hi=10.0,
        unit="m",
        doc="surface calibration: readings spread over more than this (max - min, in metres "
        "of water) mean the vehicle is not still at the surface: the average starts again",
    )
    attitude_hz: float = param(50.0, lo=1.0, hi=400.0, unit="Hz", doc="ATTITUDE rate requested")
    depth_hz: float = param(50.0, lo=1.0, hi=400.0, unit="Hz", doc="depth message rate requested")
    servo_hz: float = param(
        50.0, lo=0.0, hi=400.0, unit="Hz", doc="SERVO_OUTPUT_RAW rate requested (0 = none)"
    )
    speed_source: str = param(
        "config",
        choices=SPEED_SOURCES,
        doc="forward speed handed to the controller (Measurement.speed_mps): the configured "
        "speed_mps (no speed source: said at start), VFR_HUD.groundspeed (vfr_hud) or "
        "VFR_HUD.airspeed (vfr_hud_airspeed, ArduSub's speed through the water where it "
        "has a sensor); a missing, non-finite, out-of-range or stale reading falls back to "
        "speed_mps for that tick (counted speed_fallback)",
    )
    speed_mps: float = param(
        1.5, lo=0.1, hi=5.0, unit="m/s", doc="configured forward speed (and the fallback)"
    )
    speed_accel_max_mps2: float = param(
        0.5,
        lo=0.01,
        hi=20.0,
        unit="m/s^2",
        doc="speed gate: the fastest real change of the forward speed (REMUS 100: thrust over "
        "mass with added mass, about 0.3 m/s^2); a reading further than 0.05 m/s plus this "
        "times the time since the last accepted one is not used (speed_jump: the configured "
        "speed is flown) until speed_jump_confirm readings in a row agree",
    )
    speed_jump_confirm: int = param(
        3,
        lo=1,
        hi=1000,
        doc="speed gate: this many readings in a row beyond the gate that agree with each other "
        "are a real step and accepted (speed_step_accepted)",
    )
    depth_ref_step_max_m: float = param(
        0.5,
        lo=0.01,
        hi=10.0,
        unit="m",
        doc="a new depth reference from the flight controller (BARO2_GND_PRESS, BARO_SPEC_GRAV) "
        "that moves the measured depth by more than this is held while the vehicle is below "
        "depth_ref_surface_m, and applied (WARNING) once it is shallower",
    )
    depth_ref_surface_m: float = param(
        0.5,
        lo=0.0,
        hi=10.0,
        unit="m",
        doc="at the surface for a held depth-reference change: measured depth shallower than this",
    )
    speed_valid_max_mps: float = param(
        5.0,
        lo=0.5,
        hi=20.0,
        unit="m/s",
        doc="speed readings outside 0..this are rejected (out of range, counted)",
    )
    feedback_servo: int = param(
        9,
        lo=0,
        hi=16,
        doc="SERVO_OUTPUT_RAW output that carries the elevator (0 = no feedback, use the command)",
    )
    depth_valid_min_m: float = param(-5.0, lo=-100.0, hi=0.0, unit="m", doc="plausible range")
    depth_valid_max_m: float = param(
        1000.0, lo=1.0, hi=11000.0, unit="m", doc="depth readings beyond are rejected"
    )
    pitch_rate_valid_radps: float = param(
        math.radians(360.0),
        lo=0.1,
        hi=math.radians(2000.0),
        unit="rad/s",
        doc="pitch-rate readings beyond +-this are rejected",
    )
    heartbeat_loss_s: float = param(
        3.0, lo=0.5, hi=60.0, unit="s", doc="vehicle heartbeat gap treated as a possible reboot"
    )
    frozen_samples: int = param(
        50,
        lo=0,
        hi=100_000,
        doc="this many bit-identical readings in a row of depth, pitch or pitch rate mean a "
        "stuck sensor: safe position until the value moves again (a live Bar30 or AHRS with "
        "noise never repeats that long; counts messages, so mind the rate); 0 = off",
    )
    depth_spike_m: float = param(
        0.5,
        lo=0.0,
        hi=100.0,
        unit="m",
        doc="spike gate: a depth reading further than this (plus depth_rate_max_mps times "
        "the time since the last accepted reading) from the last accepted one is held back "
        "and counted (depth_spike); the last accepted reading stays in use; 0 = off",
    )
    depth_rate_max_mps: float = param(
        3.0,
        lo=0.0,
        hi=50.0,
        unit="m/s",
        doc="spike gate: the fastest real depth change (widens the gate with the time since "
        "the last accepted reading)",
    )
    depth_spike_confirm: int = param(
        3,
        lo=1,
        hi=1000,
        doc="spike gate: this many readings in a row beyond the gate that agree with each "
        "other (within depth_spike_m) are a real step and accepted",
    )


@dataclass(frozen=True)
class FailsafeConfig:
    """design §8: what counts as bad input or out of envelope, and where the elevator goes."""

    stale_s: float = param(
        0.5,
        mavlink="STALE",
        lo=0.01,
        hi=10.0,
        unit="s",
        doc="telemetry older than this is stale: safe position",
        live=True,
    )
    max_depth_m: float = param(
        100.0,
        mavlink="MAX_DEPTH",
        lo=0.5,
        hi=6000.0,
        unit="m",
        doc="envelope: deeper than this: safe position",
        live=True,
    )
    max_pitch_rad: float = param(
        math.radians(45.0),
        mavlink="MAX_PITCH",
        lo=math.radians(5.0),
        hi=math.radians(89.0),
        unit="rad",
        doc="envelope: |pitch| beyond this: safe position",
        live=True,
    )
    min_depth_m: float = param(
        0.5,
        lo=0.0,
        hi=100.0,
        unit="m",
        doc="surface envelope: the controller is handed a depth target no shallower than "
        "this, and while the measured depth is shallower and the vehicle pitched nose-up "
        "(climbing) no nose-up elevator is sent, trim at most (counted surface_no_climb); "
        "0 = off",
    )
    safe_mode: str = param(
        "trim",
        mavlink="SAFE_MODE",
        choices=("trim", "nose_up"),
        doc="safe elevator: trim (0) or a small nose-up angle (-nose_up_rad: positive "
        "stern-plane angle is nose-down, design §4)",
        live=True,
    )
    nose_up_rad: float = param(
        math.radians(5.0),
        mavlink="NOSE_UP",
        lo=0.0,
        hi=math.radians(20.0),
        unit="rad",
        doc="pitch-up stern-plane angle magnitude used by safe_mode nose_up",
        live=True,
    )
    resume_ticks: int = param(
        2,
        mavlink="RESUME_TICKS",
        lo=1,
        hi=1000,
        doc="consecutive good ticks before control resumes after a failsafe",
        live=True,
    )
    reset_on_resume: bool = param(
        True, doc="reset the controller (reference, integrator, estimates) when control resumes"
    )
    link_timeout_s: float = param(
        1.0,
        lo=0.05,
        hi=30.0,
        unit="s",
        doc="vehicle clock: no frame for this long (wall time): safe position, tick anyway",
    )


@dataclass(frozen=True)
class OutputConfig:
    """How the elevator command reaches the vehicle (design §6.2)."""

    form: str = param(
        "servo",
        choices=OUTPUT_FORMS,
        doc="servo: MAV_CMD_DO_SET_SERVO; rc_override: RC_CHANNELS_OVERRIDE; "
        "actuator: MAV_CMD_DO_SET_ACTUATOR (PX4)",
    )
    servo: int = param(9, lo=1, hi=16, doc="servo output number for DO_SET_SERVO (9 = AUX1)")
    rc_channel: int = param(9, lo=1, hi=18, doc="RC override channel")
    gcs_sysid: int = param(
        255, lo=1, hi=255, doc="the vehicle's GCS sysid (SYSID_MYGCS): RC override is sent as it"
    )
    gcs_compid: int = param(190, lo=0, hi=255, doc="component id used with gcs_sysid")
    actuator_index: int = param(1, lo=1, hi=6, doc="DO_SET_ACTUATOR param number (1..6)")
    actuator_set: int = param(0, lo=0, hi=255, doc="DO_SET_ACTUATOR param7 (actuator set index)")
    pwm: PwmMap = section(PwmMap, doc="angle <-> PWM (SERVOn_TRIM/MIN/MAX/REVERSED)")


@dataclass(frozen=True)
class GcsConfig:
    """What we publish to ground stations."""

    heartbeat_hz: float = param(1.0, lo=0.2, hi=10.0, unit="Hz", doc="HEARTBEAT rate")
    status_hz: float = param(
        5.0,
        mavlink="STATUS",
        lo=0.0,
        hi=50.0,
        unit="Hz",
        doc="NAMED_VALUE_FLOAT internals rate (0 = off)",
        live=True,
    )
    target_min_m: float = param(0.0, lo=-10.0, hi=100.0, unit="m", doc="shallowest depth target")
    target_max_m: float = param(
        50.0, lo=0.5, hi=6000.0, unit="m", doc="deepest depth target accepted"
    )


@dataclass(frozen=True)
class ActuationConfig:
    """How the fate of each elevator command is judged, and what a command that does not
    take effect leads to (docs/service.md "Command fate and no_actuation")."""

    ack_timeout_ticks: int = param(
        10,
        lo=0,
        hi=1000,
        doc="servo/actuator forms: commands left this many ticks in a row with no COMMAND_ACK "
        "of their kind: unanswered (0 = the vehicle is not expected to answer: no ACK evidence)",
    )
    echo_tolerance_rad: float = param(
        0.035,
        lo=0.001,
        hi=0.5,
        unit="rad",
        doc="the servo echo (SERVO_OUTPUT_RAW) further than this from every command of the "
        "last echo_latency_s contradicts them",
    )
    echo_latency_s: float = param(
        0.3,
        lo=0.0,
        hi=5.0,
        unit="s",
        doc="an echo may show any command sent this long before the tick (servo-stream period, "
        "link latency)",
    )
    echo_contradict_s: float = param(
        0.5,
        lo=0.0,
        hi=30.0,
        unit="s",
        doc="the echo contradicting the commands this long: contradicted",
    )
    critical_s: float = param(
        3.0,
        lo=0.0,
        hi=600.0,
        unit="s",
        doc="no_actuation this long: STATUSTEXT CRITICAL, heartbeat EMERGENCY and the "
        "configured authority.action (as a lost stern plane)",
    )


@dataclass(frozen=True)
class ServiceConfig:
    """Everything the onboard service needs; nested sections mirror the YAML file."""

    tick_hz: float = param(20.0, lo=1.0, hi=200.0, unit="Hz", doc="control tick rate")
    clock: str = param(
        "wall", choices=("wall", "vehicle"), doc="wall: real time; vehicle: SITL lockstep"
    )
    fine_wait_s: float = param(
        0.0005,
        lo=0.0,
        hi=0.005,
        unit="s",
        doc="wall clock: the last part of the wait to a deadline is a precise blocking sleep "
        "(absorbs timer slack; keep it below align_margin_s)",
    )
    align_to_telemetry: bool = param(
        True,
        doc="wall clock: slew the tick phase so each deadline falls align_margin_s after "
        "the vehicle's ATTITUDE arrives (fresh data every tick instead of up to a period old)",
    )
    align_margin_s: float = param(
        0.002,
        lo=0.0003,
        hi=0.02,
        unit="s",
        doc="wall clock: target time from ATTITUDE arrival to the tick deadline",
    )
    engaged: bool = param(
        True,
        doc="start with the controller engaged (false = 'off': elevator at trim until a GCS "
        "sets the controller parameter); which controller is control.controller",
    )
    target_depth_m: float | None = param(
        None, unit="m", doc="depth target at start (none = hold the first valid depth)"
    )
    log_level: str = param(
        "info", choices=("debug", "info", "warning", "error"), doc="structured log level"
    )
    link: LinkConfig = section(LinkConfig)
    telemetry: TelemetryConfig = section(TelemetryConfig)
    failsafe: FailsafeConfig = section(FailsafeConfig, mavlink="FS")
    output: OutputConfig = section(OutputConfig)
    gcs: GcsConfig = section(GcsConfig, mavlink="GCS")
    record: RecordConfig = section(RecordConfig)
    debug: DebugConfig = section(DebugConfig, doc="test hooks (off)")
    actuation: ActuationConfig = section(
        ActuationConfig, doc="command fate: ACK, servo echo, no_actuation and its escalation"
    )
    authority: AuthorityActionConfig = section(
        AuthorityActionConfig,
        doc="the action on the stern-plane authority monitor's verdict",
        mavlink="AUTH",
    )
    control: ControlConfig = section(
        ControlConfig, doc="the control core (autopilot.control): every setting live", live=True
    )

    @property
    def period_s(self) -> float:
        """Tick period in seconds."""
        return 1.0 / self.tick_hz


def check(cfg: ServiceConfig, source: str) -> list[Problem]:
    """Cross-field problems of an otherwise valid config, each naming its key and bound."""
    problems: list[Problem] = []

    def bad(key: str, message: str) -> None:
        problems.append(Problem(source, key, message))

    tel = cfg.telemetry
    for key in ("attitude_hz", "depth_hz"):
        rate = getattr(tel, key)
        if rate < cfg.tick_hz:
            bad(
                f"telemetry.{key}",
                f"{rate:g} is below the minimum {cfg.tick_hz:g} (tick_hz: needed every tick)",
            )
    if cfg.clock == "wall" and cfg.align_to_telemetry and cfg.fine_wait_s >= cfg.align_margin_s:
        bad(
            "fine_wait_s",
            f"{cfg.fine_wait_s:g} is above the maximum {cfg.align_margin_s:g} "
            "(align_margin_s: telemetry must be read before the blocking part of the wait)",
        )
    # One fin limit: control.law.elevator_limit_rad. The controller saturates at
    # it and every output form clamps to it; the PWM map's limit_rad is the servo's
    # calibration (the angle at full PWM travel), so the fin limit must lie within it.
    limit = cfg.control.law.elevator_limit_rad
    travel = cfg.output.pwm.limit_rad
    if limit > travel + 1e-12:
        bad(
            "control.law.elevator_limit_rad",
            f"{limit:g} is above the maximum {travel:g} (output.pwm.limit_rad: the "
            "servo's angle at full PWM travel, it cannot go further)",
        )
    if cfg.failsafe.nose_up_rad > limit:
        bad(
            "failsafe.nose_up_rad",
            f"{cfg.failsafe.nose_up_rad:g} is above the maximum {limit:g} "
            "(control.law.elevator_limit_rad, the fin limit)",
        )
    theta_max = cfg.control.governor.theta_max_rad
    if theta_max > cfg.failsafe.max_pitch_rad + 1e-12:
        # the reference itself would lead the vehicle out of the pitch envelope
        bad(
            "control.governor.theta_max_rad",
            f"{math.degrees(theta_max):g} deg is above the maximum "
            f"{math.degrees(cfg.failsafe.max_pitch_rad):g} deg (failsafe.max_pitch_rad)",
        )
    gcs = cfg.gcs
    if gcs.target_min_m >= gcs.target_max_m:
        bad(
            "gcs.target_min_m",
            f"{gcs.target_min_m:g} is above the maximum {gcs.target_max_m:g} (gcs.target_max_m)",
        )
    if gcs.target_max_m > cfg.failsafe.max_depth_m:
        bad(
            "gcs.target_max_m",
            f"{gcs.target_max_m:g} is above the maximum {cfg.failsafe.max_depth_m:g} "
            "(failsafe.max_depth_m)",
        )
    link = cfg.link
    scheme = link.connect.strip().split(":", 1)[0]
    if scheme in ("udpin", "udp") and link.signing_key_file and link.accept_unsigned_telemetry:
        # udpin replies go to the last sender we trust, and with signing on that is a
        # validly signed frame: a flight controller that does not sign never becomes the
        # peer, so not one elevator command would leave. Trusting its unsigned
        # frames for the reply address would let any host redirect the commands.
        bad(
            "link.connect",
            f"{link.connect} with link.signing_key_file and "
            "link.accept_unsigned_telemetry can never send a command: udpin replies only "
            "to a validly signed sender and the flight controller does not sign; use "
            "udpout:HOST:PORT to the flight controller or router (a fixed address), or "
            "sign on the flight controller and turn accept_unsigned_telemetry off",
        )
    if cfg.target_depth_m is not None and not (
        gcs.target_min_m <= cfg.target_depth_m <= gcs.target_max_m
    ):
        bad(
            "target_depth_m",
            f"{cfg.target_depth_m:g} is outside [{gcs.target_min_m:g}, {gcs.target_max_m:g}] "
            "(gcs.target_min_m, gcs.target_max_m)",
        )
    return problems


def from_mapping(data: dict[str, Any] | None, source: str = "<mapping>") -> ServiceConfig:
    """Build and cross-check a config from parsed YAML (tests, overrides)."""
    cfg = build(ServiceConfig, data, source)
    problems = check(cfg, source)
    if problems:
        raise ConfigError(problems)
    return cfg


def load(path: str | Path | None) -> ServiceConfig:
    """The config in ``path`` (all defaults when None), or a ConfigError listing every problem."""
    if path is None:
        return from_mapping(None, "<defaults>")
    cfg = load_yaml(path, ServiceConfig)
    problems = check(cfg, str(path))
    if problems:
        raise ConfigError(problems)
    return cfg
