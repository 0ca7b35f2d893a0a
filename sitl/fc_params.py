"""The simulated ArduSub's parameter table: what a user checks before a dive.

A real ArduSub has about a thousand parameters; the SITL answers the parameter protocol for
the few that decide whether the service and the flight controller agree, with ArduPilot's
names and wire types: ``SERVOn_FUNCTION/MIN/MAX/TRIM/REVERSED`` of the 16 outputs (the
elevator output from the vehicle's ``mavlink`` section, the propeller Motor1, the rest
disabled), ``BARO1_GND_PRESS`` / ``BARO2_GND_PRESS`` (the surface pressure ArduSub
calibrates at boot), ``BARO_SPEC_GRAV``, ``SYSID_THISMAV`` and ``SYSID_MYGCS``. Values
travel as ArduPilot sends them (the number cast to a float, its real type in
``param_type``). A PARAM_SET changes the elevator output's mapping live
(:meth:`ParamTable.elevator_pwm`); setting a GND_PRESS changes the reported calibration,
not the water. The table in full: docs/sitl-mavlink.md "Parameters".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auv_common.pwm import PwmMap
from auv_common.wire import MOTOR1_FUNCTION
from sitl.config import SitlConfig
from sitl.flight_controller import SERVO_OUTPUTS, mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

_INT_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767)}

_ARDUPILOT_DEFAULT_PWM = (1100, 1900, 1500)  # SERVOn_MIN, MAX, TRIM defaults


@dataclass
class Param:
    """One parameter: its value (an int for integer types) and MAV_PARAM_TYPE."""

    value: float
    ptype: int


class ParamError(ValueError):
    """A PARAM_SET the flight controller refuses (the message says why)."""


class ParamTable:
    """Ordered parameters of the simulated flight controller (index = position)."""

    def __init__(self, cfg: SitlConfig) -> None:
        m, s = cfg.mavlink, cfg.sensors
        self.elevator = m.servo_number
        self.params: dict[str, Param] = {}
        for n in range(1, SERVO_OUTPUTS + 1):
            if n == m.servo_number:
                function = m.servo_function
                lo, hi, trim, rev = m.pwm.min_us, m.pwm.max_us, m.pwm.trim_us, int(m.pwm.reversed)
            else:
                function = MOTOR1_FUNCTION if n == m.thruster_servo else 0
                (lo, hi, trim), rev = _ARDUPILOT_DEFAULT_PWM, 0
            self._add(f"SERVO{n}_FUNCTION", function, INT16)
            self._add(f"SERVO{n}_MIN", lo, INT16)
            self._add(f"SERVO{n}_MAX", hi, INT16)
            self._add(f"SERVO{n}_TRIM", trim, INT16)
            self._add(f"SERVO{n}_REVERSED", rev, INT8)
        self._add("BARO1_GND_PRESS", s.surface_pa, REAL32)
        self._add("BARO2_GND_PRESS", s.surface_pa, REAL32)
        self._add("BARO_SPEC_GRAV", s.spec_grav, REAL32)
        self._add("SYSID_THISMAV", m.sysid, INT16)
        self._add("SYSID_MYGCS", m.gcs_sysid, INT16)
        self.names: list[str] = list(self.params)
        self.lies: dict[str, Param] = {}  # reported instead of the value (report())
        self._limit_rad = m.pwm.limit_rad

    def _add(self, name: str, value: float, ptype: int) -> None:
        self.params[name] = Param(value, ptype)

    def __len__(self) -> int:
        return len(self.names)

    def get(self, name: str) -> Param | None:
        return self.params.get(name)

    def reported(self, name: str) -> Param:
        """What PARAM_VALUE says of ``name``: a lie of :meth:`report`, else the value."""
        return self.lies.get(name) or self.params[name]

    def report(self, name: str, value: float, ptype: int | None = None) -> None:
        """From now on report ``name`` as ``value`` (sent with ``ptype``, default its own
        type) whatever it is: a lying flight controller (a scenario's ``fc_param``). What
        the parameter does (the elevator's PWM map) is unchanged."""
        own = self.params[name].ptype
        self.lies[name] = Param(value, own if ptype is None else ptype)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def function(self, servo: int) -> int:
        """SERVOn_FUNCTION of output ``servo`` (1-16)."""
        return int(self.params[f"SERVO{servo}_FUNCTION"].value)

    def elevator_pwm(self) -> PwmMap:
        """The elevator output's PWM map as its SERVOn_MIN/MAX/TRIM/REVERSED say now."""
        n = self.elevator
        p = self.params
        return PwmMap(
            trim_us=int(p[f"SERVO{n}_TRIM"].value),
            min_us=int(p[f"SERVO{n}_MIN"].value),
            max_us=int(p[f"SERVO{n}_MAX"].value),
            reversed=bool(p[f"SERVO{n}_REVERSED"].value),
            limit_rad=self._limit_rad,
        )

    def set(self, name: str, value: float) -> Param:
        """Set ``name`` to ``value`` (rounded for integer types); refuses what cannot be."""
        param = self.params.get(name)
        if param is None:
            raise ParamError(f"unknown parameter {name!r}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if param.ptype == REAL32:
            new: float = float(value)
        else:
            lo, hi = _INT_RANGE[param.ptype]
            new = round(value)
            if not lo <= new <= hi:
                raise ParamError(f"{name}: {value:g} outside {lo}..{hi}")
            if name.endswith("_REVERSED") and new not in (0, 1):
                raise ParamError(f"{name}: {value:g} is not 0 or 1")
        old = param.value
        param.value = new
        if name.startswith(f"SERVO{self.elevator}_"):
            try:
                self.elevator_pwm()  # MIN < TRIM < MAX must still hold
            except ValueError as exc:
                param.value = old
                raise ParamError(f"{name}: {exc}") from None
        return param


__all__ = [
    "INT8",
    "INT16",
    "REAL32",
    "Param",
    "ParamError",
    "ParamTable",
]
