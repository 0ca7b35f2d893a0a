"""SERVO_OUTPUT_RAW: the 16 servo outputs; the elevator's is the commanded fin as PWM.

As ArduSub, an output nothing has driven yet reads 0: the elevator's too, until its first
command (or SURFACE's trim)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.config import MessageRates
from sitl.flight_controller import mavlink
from sitl.sensors import Sensed

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController

MSG_ID = mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW
NAME = "SERVO_OUTPUT_RAW"
NEEDS_SENSE = True


def rate_hz(rates: MessageRates) -> float:
    return rates.servo_output_raw_hz


def build(fc: FlightController, sensed: Sensed | None, _boot_ms: int) -> bytes | None:
    assert sensed is not None
    pwm = list(fc.servo_pwm)
    if fc.fin_source != "none":
        pwm[fc.mcfg.servo_number - 1] = fc.pwm.angle_to_pwm(sensed.fin_cmd_rad)
    time_us = round(sensed.time_s * 1e6) & 0xFFFFFFFF
    return fc.enc.pack(mavlink.MAVLink_servo_output_raw_message, time_us, 0, *pwm)
