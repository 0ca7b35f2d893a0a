"""VFR_HUD: speed, altitude (minus depth) and climb (minus depth rate)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.config import MessageRates
from sitl.flight_controller import mavlink
from sitl.sensors import Sensed

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController

MSG_ID = mavlink.MAVLINK_MSG_ID_VFR_HUD
NAME = "VFR_HUD"
NEEDS_SENSE = True


def rate_hz(rates: MessageRates) -> float:
    return rates.vfr_hud_hz


def build(fc: FlightController, sensed: Sensed | None, _boot_ms: int) -> bytes | None:
    d = fc.depth(sensed)
    if d is None:
        return None
    assert sensed is not None
    speed = fc.reported_speed(sensed.speed_mps)
    return fc.enc.pack(mavlink.MAVLink_vfr_hud_message, speed, speed, 0, 0, -d, -fc.depth_rate())
