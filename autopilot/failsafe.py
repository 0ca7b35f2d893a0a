"""Failsafes (design §8): bad or old telemetry and envelope limits never reach the controller.

Each tick :meth:`Failsafe.assess` turns the latest samples into a
:class:`~autopilot.control.types.Measurement`, or a reason why not (missing, non-finite,
out of range, frozen, stale, beyond the envelope), and the tick sends the safe position
instead. :meth:`Failsafe.update` keeps the mode across ticks and returns the transitions
(enter, reason changed, resume) the service announces; control resumes after
``resume_ticks`` good ticks, the controller reset if ``reset_on_resume``. The safe elevator
is trim or ``-nose_up_rad`` (a positive stern-plane angle is nose-down, design §4). The
surface envelope is here too (``failsafe.min_depth_m``): :meth:`Failsafe.control_target`
keeps the target below the floor and :meth:`Failsafe.envelope_command` replaces a nose-up
command by trim while above the floor and pitched nose-up (docs/service.md "Failsafes").
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from autopilot.config import FailsafeConfig, TelemetryConfig
from autopilot.control.types import Measurement
from autopilot.telemetry import Sample, Telemetry


@dataclass(frozen=True)
class Assessment:
    """This tick's verdict on the telemetry."""

    meas: Measurement | None  # None: do not control
    code: str = ""  # short machine-readable cause, e.g. "stale_depth"; "" when good
    reason: str = ""  # human text for STATUSTEXT and logs

    @property
    def ok(self) -> bool:
        return self.meas is not None


@dataclass(frozen=True)
class Transition:
    """A change of failsafe state to announce."""

    kind: str  # "enter" | "change" | "resume"
    reason: str


def safe_elevator_rad(cfg: FailsafeConfig) -> float:
    """The configured safe stern-plane angle (trim, or nose-up = negative angle)."""
    return 0.0 if cfg.safe_mode == "trim" else -cfg.nose_up_rad


class Failsafe:
    """Telemetry checks and the failsafe state machine."""

    def __init__(
        self, cfg: FailsafeConfig, tel_cfg: TelemetryConfig, useful_speed_mps: float = 0.0
    ) -> None:
        self.cfg = cfg
        self.tel_cfg = tel_cfg
        # A measured speed below this (control.vehicle.min_speed_mps, the model's floor: the
        # fin's useful speed) is not flown: the configured speed is.
        self.useful_speed_mps = useful_speed_mps
        self.active = True  # no data yet: start safe
        self.reason = "waiting for telemetry"
        self.code = "no_data"
        self._good = 0
        self.counts: Counter[str] = Counter()
        # Whether the last measurement's speed came from the speed source (False: the
        # configured speed_mps, no source or its reading unusable; counted speed_fallback).
        self.speed_measured = False
        self.speed_problem = "no reading"  # why the speed source's reading is not used
        self._speed_was_useful = False  # a reading at the fin's useful speed was flown

    def reconfigure(
        self, cfg: FailsafeConfig, tel_cfg: TelemetryConfig, useful_speed_mps: float
    ) -> None:
        """Live settings changed (PARAM_SET): the thresholds apply from the next tick."""
        self.cfg, self.tel_cfg, self.useful_speed_mps = cfg, tel_cfg, useful_speed_mps

    @property
    def safe_elevator_rad(self) -> float:
        return safe_elevator_rad(self.cfg)

    def _check(
        self,
        tel: Telemetry,
        name: str,
        s: Sample | None,
        now_s: float,
        now_ms: int | None,
        vehicle: bool,
    ) -> tuple[str, str] | None:
        if s is None:
            return f"missing_{name}", f"no {name} yet"
        if not s.valid:
            code = "nonfinite" if s.reason == "non-finite" else "range"
            if s.reason.startswith("frozen"):
                code = "frozen"
            return f"{code}_{name}", f"{name} {s.reason}"
        age = tel.age_s(s, now_s, now_ms, vehicle)
        if age > self.cfg.stale_s:
            return f"stale_{name}", f"{name} stale {age:.2f}s>{self.cfg.stale_s:.2f}s"
        return None

    def assess(
        self,
        tel: Telemetry,
        now_s: float,
        now_vehicle_ms: int | None,
        vehicle_clock: bool,
        last_command_rad: float,
    ) -> Assessment:
        """Measurement for the controller, or why there is none this tick."""
        for name, sample in (
            ("depth", tel.depth),
            ("pitch", tel.pitch),
            ("pitch_rate", tel.pitch_rate),
        ):
            bad = self._check(tel, name, sample, now_s, now_vehicle_ms, vehicle_clock)
            if bad is not None:
                return Assessment(None, *bad)
        assert tel.depth is not None and tel.pitch is not None and tel.pitch_rate is not None
        depth, pitch = tel.depth.value, tel.pitch.value
        if depth > self.cfg.max_depth_m:
            text = f"depth {depth:.1f}m beyond envelope {self.cfg.max_depth_m:g}m"
            return Assessment(None, "envelope_depth", text)
        if abs(pitch) > self.cfg.max_pitch_rad:
            text = (
                f"pitch {math.degrees(pitch):.0f}deg beyond envelope "
                f"{math.degrees(self.cfg.max_pitch_rad):.0f}deg"
            )
            return Assessment(None, "envelope_pitch", text)
        applied = last_command_rad
        el = tel.elevator
        if (
            el is not None
            and el.valid
            and tel.age_s(el, now_s, now_vehicle_ms, vehicle_clock) <= self.cfg.stale_s
        ):
            applied = el.value
        speed, self.speed_measured = self.tel_cfg.speed_mps, False
        sp = tel.speed
        if sp is None:
            self.speed_problem = "no reading"
        elif not sp.valid:
            self.speed_problem = f"{sp.value:.2f} m/s {sp.reason}"
        elif (age := tel.age_s(sp, now_s, now_vehicle_ms, vehicle_clock)) > self.cfg.stale_s:
            self.speed_problem = f"stale {age:.2f}s"
        elif sp.value < self.useful_speed_mps and self._speed_was_useful:
            # at speed before, now below the fin's useful speed: not flown. A vehicle slow
            # from its first reading on (propeller off) is flown slow: the authority
            # monitor's no_authority verdict holds the elevator at trim then.
            self.speed_problem = (
                f"{sp.value:.2f} m/s below the fin's useful {self.useful_speed_mps:.2f} m/s"
            )
        else:
            speed, self.speed_measured, self.speed_problem = sp.value, True, ""
            self._speed_was_useful |= sp.value >= self.useful_speed_mps
        if not self.speed_measured and self.tel_cfg.speed_source != "config":
            self.counts["speed_fallback"] += 1
        meas = Measurement(
            depth_m=depth,
            pitch_rad=pitch,
            pitch_rate_radps=tel.pitch_rate.value,
            elevator_applied_rad=applied,
            speed_mps=speed,
        )
        return Assessment(meas)

    def control_target(self, target_m: float) -> float:
        """The depth target the controller is handed: never shallower than the floor."""
        return max(target_m, self.cfg.min_depth_m)

    def held_target(self, target_m: float) -> float | None:
        """The floor a shallower target is held at (for announcing it), else None."""
        return self.cfg.min_depth_m if target_m < self.cfg.min_depth_m else None

    def envelope_command(self, cmd_rad: float, meas: Measurement) -> tuple[float, bool]:
        """(command to send, whether the surface envelope changed it). Above the floor and
        already nose-up (climbing), a nose-up fin could only climb further: trim. Nose-up
        fin that levels a vehicle pitched down (descending) is allowed."""
        if cmd_rad < 0.0 and meas.depth_m < self.cfg.min_depth_m and meas.pitch_rad > 0.0:
            return 0.0, True
        return cmd_rad, False

    def update(self, a: Assessment) -> tuple[bool, Transition | None]:
        """Advance the state with this tick's assessment: (control now?, transition or None)."""
        if not a.ok:
            self._good = 0
            self.counts[a.code] += 1
            if not self.active:
                self.active, self.code, self.reason = True, a.code, a.reason
                return False, Transition("enter", a.reason)
            if a.code != self.code:
                self.code, self.reason = a.code, a.reason
                return False, Transition("change", a.reason)
            self.reason = a.reason
            return False, None
        if not self.active:
            return True, None
        self._good += 1
        if self._good >= self.cfg.resume_ticks:
            self.active, self.code, self.reason = False, "", ""
            return True, Transition("resume", "telemetry good")
        return False, None

    def force(self, code: str, reason: str) -> Transition | None:
        """Enter failsafe for a cause outside the telemetry (link lost, controller output)."""
        return self.update(Assessment(None, code, reason))[1]
