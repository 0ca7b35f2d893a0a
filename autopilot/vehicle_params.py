"""Reading the flight controller's parameters back (MAVLink parameter protocol).

The service must agree with the flight controller on settings it cannot change itself:
which output is the stern plane and how it maps PWM (``SERVOn_FUNCTION/MIN/MAX/TRIM/
REVERSED``), and the depth reference (``BARO2_GND_PRESS`` or ``BARO1_GND_PRESS``,
``BARO_SPEC_GRAV``). :class:`ParamClient` reads them with ``PARAM_REQUEST_READ`` (retries,
ArduPilot's value encoding); every value passes :func:`check_fc_param` (the declared
bounds of the settings they stand for; a refused value is never stored).
:func:`servo_mismatches` names what disagrees with ``output`` (also for ``autopilot
fin-check``); :func:`read_startup_params` is the start-up read the depth-reference keeper's
``fc_params`` task runs (:mod:`autopilot.depth_ref`); :func:`resolve_reference` puts the
config's pinned values over the flight controller's; :class:`SurfaceCalibration` is the
fallback without ``BAROn_GND_PRESS`` (readings at the surface averaged, as ArduSub does at
boot). No motion is ever commanded here (docs/service.md "Depth reference and output
mapping at start").
"""

from __future__ import annotations

import asyncio
import math
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import SPEC_GRAV_RANGE, SURFACE_PA_RANGE
from auv_common.pressure import PA_PER_M_FRESH_WATER
from auv_common.pwm import PwmMap
from auv_common.settings import declared_bounds
from auv_common.wire import (
    RCIN_BASE,
    SERVO_FUNCTION_RANGE,
    SET_SERVO_FUNCTIONS,
    param_id_bytes,
    param_id_text,
)

_INT_TYPES = frozenset(
    {
        mavlink.MAV_PARAM_TYPE_UINT8,
        mavlink.MAV_PARAM_TYPE_INT8,
        mavlink.MAV_PARAM_TYPE_UINT16,
        mavlink.MAV_PARAM_TYPE_INT16,
        mavlink.MAV_PARAM_TYPE_UINT32,
        mavlink.MAV_PARAM_TYPE_INT32,
    }
)

SERVO_FIELDS = ("FUNCTION", "MIN", "MAX", "TRIM", "REVERSED")
BARO_EXTERNAL = 2  # ArduSub: BARO1 the flight controller's own sensor, BARO2 the Bar30


# ArduPilot (GCS_Common ``_handle_command_preflight_calibration_baro``): a barometer
# calibration on MAV_CMD_PREFLIGHT_CALIBRATION (param3 = 1) is announced with the
# STATUSTEXT "Updating barometer calibration", then "Barometer calibration complete",
# and a COMMAND_ACK of MAV_CMD_PREFLIGHT_CALIBRATION; "Calibrating barometer" /
# "barometer calibration complete" at boot in the older vehicles.
BARO_CALIBRATED_TEXT = re.compile(r"barometer (\d+ )?calibration complete")
# (ArduSub 4.7 at boot: "Barometer 1 calibration complete", one per sensor.)
STANDARD_SPEC_GRAV = 1.0  # ArduSub's BARO_SPEC_GRAV default (fresh water)


def depth_baro(depth_source: str) -> int | None:
    """The BAROn whose GND_PRESS the depth source is decoded with (None: the flight
    controller sends depth already converted, no reference needed here)."""
    return BARO_EXTERNAL if depth_source == "scaled_pressure2" else None


class Sender(Protocol):
    def send(self, msg: Any) -> None: ...


@dataclass(frozen=True)
class ParamValue:
    """One parameter as the flight controller reported it."""

    name: str
    value: float  # an int for integer types
    ptype: int


def decode_value(value: float, ptype: int) -> float:
    """``param_value`` as ArduPilot means it: integer types are the number cast to float."""
    if ptype in _INT_TYPES and math.isfinite(value):
        return round(value)
    return float(value)


@dataclass(frozen=True)
class FcBound:
    """The plausible range of one flight-controller parameter and its kind."""

    lo: float
    hi: float
    unit: str
    integer: bool  # an integer parameter (ArduPilot INT8/INT16); else REAL32


def fc_param_bounds(name: str) -> FcBound | None:
    """The declared bounds a flight-controller parameter the service reads must meet (None:
    not one the service reads). The same bounds as the settings they stand for: the depth
    reference's as ``telemetry.surface_pa`` / ``telemetry.spec_grav``, the PWM values' as
    ``output.pwm``'s (``auv_common.settings.declared_bounds``)."""
    if name == "BARO_SPEC_GRAV":
        return FcBound(*SPEC_GRAV_RANGE, "", False)
    if name.startswith("BARO") and name.endswith("_GND_PRESS"):
        return FcBound(*SURFACE_PA_RANGE, "Pa", False)
    if name.startswith("SERVO"):
        field = name.rpartition("_")[2]
        if field in ("MIN", "MAX", "TRIM"):
            return FcBound(*declared_bounds(PwmMap, f"{field.lower()}_us"), "us", True)
        if field == "REVERSED":
            return FcBound(0.0, 1.0, "", True)
        if field == "FUNCTION":
            return FcBound(*SERVO_FUNCTION_RANGE, "", True)
    return None


def _type_name(ptype: int) -> str:
    entry = mavlink.enums["MAV_PARAM_TYPE"].get(ptype)
    return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry else str(ptype)


def check_fc_param(name: str, value: float, ptype: int) -> str | None:
    """Why a flight controller's value of ``name`` is refused (None: plausible), naming the
    value and the bound: not finite, a wrong type, not an integer, outside the bounds."""
    b = fc_param_bounds(name)
    if b is None:
        return None
    unit = f" {b.unit}" if b.unit else ""
    if not math.isfinite(value):
        return f"{name} {value} refused: not finite"
    if b.integer and ptype not in _INT_TYPES and ptype != mavlink.MAV_PARAM_TYPE_REAL32:
        return f"{name} refused: param_type {_type_name(ptype)} (an integer type expected)"
    if not b.integer and ptype != mavlink.MAV_PARAM_TYPE_REAL32:
        return f"{name} {value:g} refused: param_type {_type_name(ptype)} (REAL32 expected)"
    if b.integer and value != round(value):
        return f"{name} {value:g} refused: not an integer"
    if not b.lo <= value <= b.hi:
        return f"{name} {value:g} refused: outside [{b.lo:g}, {b.hi:g}]{unit}"
    return None


class ParamClient:
    """Reads named parameters of one flight controller with PARAM_REQUEST_READ."""

    def __init__(
        self,
        link: Sender,
        target_system: int,
        target_component: int,
        on_refused: Any = None,
    ) -> None:
        self.link = link
        self.target_system = target_system
        self.target_component = target_component
        self.values: dict[str, ParamValue] = {}  # the last plausible value of each name
        self.refused: dict[str, str] = {}  # why the last value of a name was refused
        self.on_refused = on_refused  # called (name, reason) for each refused value
        self._changed = asyncio.Event()

    def on_message(self, msg: Any) -> str | None:
        """Feed every received message; a PARAM_VALUE from the target is remembered when
        :func:`check_fc_param` finds it plausible, else refused (the last good value stays).
        Returns the name of a PARAM_VALUE taken in, None otherwise."""
        if msg.get_type() != "PARAM_VALUE":
            return None
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (
            self.target_system,
            self.target_component,
        ):
            return None
        name = param_id_text(msg.param_id)
        raw, ptype = float(msg.param_value), int(msg.param_type)
        value = decode_value(raw, ptype)
        why = check_fc_param(name, value, ptype)
        self._changed.set()
        if why is not None:
            self.refused[name] = why
            if self.on_refused is not None:
                self.on_refused(name, why)
            return None
        self.refused.pop(name, None)
        self.values[name] = ParamValue(name, value, ptype)
        return name

    def request(self, name: str) -> None:
        """Send one PARAM_REQUEST_READ by name."""
        self.link.send(
            mavlink.MAVLink_param_request_read_message(
                self.target_system, self.target_component, param_id_bytes(name), -1
            )
        )

    async def read(
        self, names: Iterable[str], timeout_s: float = 1.0, attempts: int = 3
    ) -> dict[str, ParamValue]:
        """The values of ``names`` (fresh reads); a name never answered is left out."""
        wanted = list(dict.fromkeys(names))
        for name in wanted:
            self.values.pop(name, None)
            self.refused.pop(name, None)

        def answered(n: str) -> bool:  # a refused value is an answer too (not asked again)
            return n in self.values or n in self.refused

        for _ in range(attempts):
            missing = [n for n in wanted if not answered(n)]
            if not missing:
                break
            for name in missing:
                self.request(name)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + timeout_s
            while not all(answered(n) for n in wanted):
                left = deadline - loop.time()
                if left <= 0:
                    break
                self._changed.clear()
                try:
                    await asyncio.wait_for(self._changed.wait(), left)
                except TimeoutError:
                    break
        return {n: self.values[n] for n in wanted if n in self.values}


@dataclass(frozen=True)
class ServoParams:
    """SERVOn_FUNCTION/MIN/MAX/TRIM/REVERSED of one output (None: not reported)."""

    servo: int
    function: int | None
    min_us: int | None
    max_us: int | None
    trim_us: int | None
    reversed: bool | None
    refused: tuple[str, ...] = ()  # values the flight controller sent that were refused


def servo_param_names(servo: int) -> list[str]:
    return [f"SERVO{servo}_{f}" for f in SERVO_FIELDS]


def servo_params(
    values: dict[str, ParamValue], servo: int, refused: dict[str, str] | None = None
) -> ServoParams:
    """Pick output ``servo``'s five parameters out of ``values`` (plausible ones, see
    :meth:`ParamClient.on_message`; ``refused`` says why others were not taken)."""

    def get(field: str) -> int | None:
        v = values.get(f"SERVO{servo}_{field}")
        if v is None or check_fc_param(v.name, v.value, v.ptype) is not None:
            return None
        return int(v.value)

    names = servo_param_names(servo)
    bad = tuple(why for n, why in (refused or {}).items() if n in names)

    rev = get("REVERSED")
    return ServoParams(
        servo,
        get("FUNCTION"),
        get("MIN"),
        get("MAX"),
        get("TRIM"),
        None if rev is None else bool(rev),
        bad,
    )


def servo_mismatches(sp: ServoParams, pwm: PwmMap, form: str, rc_channel: int = 0) -> list[str]:
    """What the flight controller's output says differently from the config (empty: agree).

    Covers the function (for ``servo``, one DO_SET_SERVO may drive; for
    ``rc_override``, RCIN``rc_channel``), MIN/MAX/TRIM and REVERSED; a parameter the
    flight controller did not report is named too.
    """
    n = sp.servo
    out: list[str] = list(sp.refused)

    def unreported(field: str) -> bool:  # not reported (a refused value is named above)
        return not any(r.startswith(f"SERVO{n}_{field} ") for r in sp.refused)

    if sp.function is None:
        if unreported("FUNCTION"):
            out.append(f"SERVO{n}_FUNCTION not reported")
    elif form == "servo" and sp.function not in SET_SERVO_FUNCTIONS:
        out.append(
            f"SERVO{n}_FUNCTION = {sp.function}: assigned to a function, DO_SET_SERVO is refused "
            "(set 0)"
        )
    elif form == "rc_override" and sp.function != RCIN_BASE + rc_channel:
        out.append(
            f"SERVO{n}_FUNCTION = {sp.function}, RC override needs RCIN{rc_channel} "
            f"({RCIN_BASE + rc_channel})"
        )
    for field, fc_value, cfg_value, key in (
        ("MIN", sp.min_us, pwm.min_us, "min_us"),
        ("MAX", sp.max_us, pwm.max_us, "max_us"),
        ("TRIM", sp.trim_us, pwm.trim_us, "trim_us"),
    ):
        if fc_value is None:
            if unreported(field):
                out.append(f"SERVO{n}_{field} not reported")
        elif fc_value != cfg_value:
            out.append(f"SERVO{n}_{field} = {fc_value}, output.pwm.{key} = {cfg_value}")
    if sp.reversed is None:
        if unreported("REVERSED"):
            out.append(f"SERVO{n}_REVERSED not reported")
    elif sp.reversed != pwm.reversed:
        out.append(
            f"SERVO{n}_REVERSED = {int(sp.reversed)}, output.pwm.reversed = "
            f"{str(pwm.reversed).lower()}"
        )
    return out


def baro_param_names(baro: int = BARO_EXTERNAL) -> list[str]:
    return [f"BARO{baro}_GND_PRESS", "BARO_SPEC_GRAV"]


@dataclass(frozen=True)
class DepthReference:
    """What the flight controller uses to turn pressure into depth."""

    surface_pa: float
    spec_grav: float
    source: str  # e.g. "BARO2_GND_PRESS"


def depth_reference(
    values: dict[str, ParamValue], baro: int = BARO_EXTERNAL
) -> DepthReference | None:
    """Surface pressure and specific gravity from the values read; None if not both valid."""
    press = values.get(f"BARO{baro}_GND_PRESS")
    grav = values.get("BARO_SPEC_GRAV")
    if press is None or grav is None:
        return None
    for v in (press, grav):  # ArduSub reports 0 before its first calibration
        if check_fc_param(v.name, float(v.value), v.ptype) is not None:
            return None
    return DepthReference(float(press.value), float(grav.value), f"BARO{baro}_GND_PRESS")


def reference_disagrees(
    old: DepthReference | None,
    new: DepthReference,
    press_hpa: float,
    fc_depth_m: float,
    tolerance_m: float,
) -> str | None:
    """Why ``new`` is refused by the cross-check with the flight controller's own depth
    (VFR_HUD, from the same sensor with the reference it really uses), None when it agrees:
    the pressure decoded with ``new`` is more than ``tolerance_m`` off ``fc_depth_m`` while
    with ``old`` it was not (two sources: the one that changed is the suspect)."""
    d_new = (press_hpa * 100.0 - new.surface_pa) / (PA_PER_M_FRESH_WATER * new.spec_grav)
    if not math.isfinite(d_new) or abs(d_new - fc_depth_m) <= tolerance_m:
        return None
    if old is not None:
        d_old = (press_hpa * 100.0 - old.surface_pa) / (PA_PER_M_FRESH_WATER * old.spec_grav)
        if abs(d_old - fc_depth_m) > tolerance_m:
            return None  # the old one disagreed too: no source to prefer
    return (
        f"Depth ref {new.surface_pa:.0f} Pa SG {new.spec_grav:.3f} refused: depth {d_new:.2f} m, "
        f"the flight controller's own {fc_depth_m:.2f} m"
    )


def reference_shift_m(old: DepthReference, new: DepthReference, depth_m: float) -> float:
    """How far the measured depth moves at ``depth_m`` (decoded with ``old``) when the
    reference becomes ``new``: the same pressure, decoded again."""
    press_pa = old.surface_pa + PA_PER_M_FRESH_WATER * old.spec_grav * depth_m
    depth_new = (press_pa - new.surface_pa) / (PA_PER_M_FRESH_WATER * new.spec_grav)
    return abs(depth_new - depth_m)


@dataclass(frozen=True)
class StartupParams:
    """What the service learns at start: mismatches to warn about, the depth reference."""

    servo: ServoParams
    mismatches: list[str]
    depth: DepthReference | None
    values: dict[str, ParamValue]


async def read_startup_params(
    client: ParamClient,
    servo: int,
    pwm: PwmMap,
    form: str,
    rc_channel: int = 0,
    baro: int = BARO_EXTERNAL,
    timeout_s: float = 1.0,
    attempts: int = 3,
) -> StartupParams:
    """Read the output's and the barometer's parameters; compare; never commands motion.

    The service calls this once the flight controller's heartbeat is seen (and again
    after a barometer calibration), logs each mismatch as a warning, and takes
    ``depth`` as its surface pressure / specific gravity unless its config pins them.
    """
    names = [*servo_param_names(servo), *baro_param_names(baro)]
    values = await client.read(names, timeout_s=timeout_s, attempts=attempts)
    sp = servo_params(values, servo, client.refused)
    return StartupParams(
        sp, servo_mismatches(sp, pwm, form, rc_channel), depth_reference(values, baro), values
    )


def resolve_reference(
    pinned_surface_pa: float | None,
    pinned_spec_grav: float | None,
    fc: DepthReference | None,
    calibrated_pa: float | None = None,
    fc_silent: bool = False,
) -> DepthReference | None:
    """The depth reference to decode with, or None while it is not known yet.

    Each of the two values comes from, in order: the config (pinned), the flight
    controller's parameters (``fc``), and, once the flight controller is known to have
    none (``fc_silent``: no valid answer after every attempt), the surface calibration
    (``calibrated_pa``) and ArduSub's default specific gravity (1.0)."""
    parts: list[str] = []
    if pinned_surface_pa is not None:
        surface: float | None = pinned_surface_pa
        parts.append("config surface_pa")
    elif fc is not None:
        surface = fc.surface_pa
        parts.append(fc.source)
    elif fc_silent and calibrated_pa is not None:
        surface = calibrated_pa
        parts.append("surface calibration")
    else:
        surface = None
    if pinned_spec_grav is not None:
        grav: float | None = pinned_spec_grav
        parts.append("config spec_grav")
    elif fc is not None:
        grav = fc.spec_grav
        parts.append("BARO_SPEC_GRAV")
    elif fc_silent:
        grav = STANDARD_SPEC_GRAV
        parts.append("default spec_grav")
    else:
        grav = None
    if surface is None or grav is None:
        return None
    return DepthReference(surface, grav, ", ".join(parts))


class SurfaceCalibration:
    """The surface pressure from ``samples`` readings in a row, as ArduSub calibrates
    its barometers at boot (the vehicle at the surface, the readings averaged).

    The readings must agree: if they spread over more than ``spread_pa`` (the vehicle
    is moving, waves, not at the surface yet) or one is not a plausible surface
    pressure (``lo_pa``..``hi_pa``) or not finite, the average starts again. Pure: fed
    one absolute pressure at a time, no clock."""

    def __init__(self, samples: int, spread_pa: float, lo_pa: float, hi_pa: float) -> None:
        self.samples = samples
        self.spread_pa = spread_pa
        self.lo_pa, self.hi_pa = lo_pa, hi_pa
        self._values: list[float] = []
        self.restarts = 0  # times the readings disagreed and the average began again
        self.result: float | None = None

    def feed(self, press_pa: float) -> float | None:
        """Take one reading; the calibrated surface pressure once there are enough."""
        if self.result is not None:
            return self.result
        v = float(press_pa)
        if not (math.isfinite(v) and self.lo_pa <= v <= self.hi_pa):
            if self._values:
                self.restarts += 1
            self._values.clear()
            return None
        vals = self._values
        vals.append(v)
        if max(vals) - min(vals) > self.spread_pa:
            self.restarts += 1
            vals[:] = [v]
        if len(vals) >= self.samples:
            self.result = math.fsum(vals) / len(vals)
        return self.result


# The message types that can report a barometer calibration (is_baro_calibration).
BARO_CALIBRATION_KINDS = ("STATUSTEXT", "COMMAND_ACK")


def is_baro_calibration(msg: Any) -> bool:
    """Whether a message from the flight controller reports a finished barometer
    calibration: the STATUSTEXT ArduPilot sends, or an accepted COMMAND_ACK of
    MAV_CMD_PREFLIGHT_CALIBRATION (a GCS's "calibrate pressure")."""
    kind = msg.get_type()
    if kind == "STATUSTEXT":
        text = msg.text
        if isinstance(text, bytes):
            text = text.decode("ascii", errors="replace")
        return BARO_CALIBRATED_TEXT.search(str(text).lower()) is not None
    if kind == "COMMAND_ACK":
        return (
            msg.command == mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
            and msg.result == mavlink.MAV_RESULT_ACCEPTED
        )
    return False
