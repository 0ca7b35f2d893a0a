"""MAV_CMD_DO_SET_SERVO: param1 servo number, param2 PWM; held until the next one (no timeout).

As ArduSub (AP_ServoRelayEvents): an output whose SERVOn_FUNCTION is assigned to
something (a motor, ...) refuses it with MAV_RESULT_FAILED and a STATUSTEXT
"ServoRelayEvent: Channel n is already in use"; only disabled, RC-passthrough,
RCINn and a few payload functions may be driven (:data:`SET_SERVO_FUNCTIONS`).
The elevator output's SERVOn_MIN/MAX/TRIM/REVERSED map the PWM to a fin angle
(REVERSED gives the fin the opposite sign). The ``output_channel_offset`` test
knob applies command ``n`` to output ``n + offset`` (a wiring mistake); ``output_mirrored``
drives the elevator mirrored about its trim (a reversal the parameters do not show).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from auv_common.wire import SET_SERVO_FUNCTIONS
from sitl.flight_controller import SERVO_OUTPUTS, UINT16_MAX, clamp_int, mavlink
from sitl.streams import statustext

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link


def handle(fc: FlightController, msg: Any, link: Link) -> int:
    servo, pwm_us = msg.param1, msg.param2
    elevator = fc.mcfg.servo_number
    offset = fc.mcfg.output_channel_offset
    if not math.isfinite(servo) or not math.isfinite(pwm_us):
        fc.bad("nonfinite_param", f"DO_SET_SERVO({servo}, {pwm_us})")
        if math.isfinite(servo) and round(servo) + offset == elevator:
            fc.got_command = True  # an elevator command, rejected: the fin holds
        return mavlink.MAV_RESULT_DENIED
    number = round(servo)
    output = number + offset
    if number == servo and SERVO_OUTPUTS < number <= 2 * SERVO_OUTPUTS:
        # ArduSub without SERVO_32_ENABLE has no such output: it refuses it as in use
        fc.stats["cmd_set_servo_refused"] += 1
        fc.emit(statustext.build(fc, f"ServoRelayEvent: Channel {number} is already in use"), link)
        return mavlink.MAV_RESULT_FAILED
    if number != servo or not 1 <= number <= SERVO_OUTPUTS or not 1 <= output <= SERVO_OUTPUTS:
        fc.bad("bad_servo_number", f"DO_SET_SERVO servo {servo:g}")
        return mavlink.MAV_RESULT_DENIED
    if fc.params.function(output) not in SET_SERVO_FUNCTIONS:
        fc.stats["cmd_set_servo_refused"] += 1
        fc.emit(statustext.build(fc, f"ServoRelayEvent: Channel {number} is already in use"), link)
        if output == elevator:
            fc.got_command = True  # answered (refused): the lockstep frame is not held
        return mavlink.MAV_RESULT_FAILED
    if output != elevator:
        fc.servo_pwm[output - 1] = clamp_int(pwm_us, 0, UINT16_MAX)
        return mavlink.MAV_RESULT_ACCEPTED
    fc.stats["cmd_set_servo"] += 1
    if fc.mcfg.output_mirrored:  # the output_mirrored test knob: a lying output
        pwm_us = 2 * fc.pwm.trim_us - pwm_us
    pwm_us = fc.clamp_pwm(pwm_us, "DO_SET_SERVO")
    fc.apply_fin(fc.pwm.pwm_to_angle(pwm_us), "servo")
    fc.got_command = True
    return mavlink.MAV_RESULT_ACCEPTED
