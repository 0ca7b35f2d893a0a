"""PARAM_VALUE: one parameter as ArduPilot sends it (value cast to float, its real type)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.flight_controller import mavlink

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController


def build(fc: FlightController, name: str) -> bytes:
    table = fc.params
    param = table.reported(name)
    return fc.enc.pack(
        mavlink.MAVLink_param_value_message,
        name.encode(),
        float(param.value),
        param.ptype,
        len(table),
        table.index(name),
    )
