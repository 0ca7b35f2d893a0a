"""MAV_CMD_DO_SET_ACTUATOR (PX4 form): params 1-6 normalized -1..1, NaN = unchanged.

Refused with MAV_RESULT_FAILED while the elevator's output is assigned to another
function (SERVOn_FUNCTION a motor, ...: no output is left to carry the actuator), as
DO_SET_SERVO is; accepted again when it is disabled, an RC passthrough or an actuator
function (ArduPilot's Actuator1..6, 184-189). (ArduSub 4.7 answers every DO_SET_ACTUATOR
UNSUPPORTED: docs/sitl-mavlink.md.)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from auv_common.wire import SET_SERVO_FUNCTIONS
from sitl.flight_controller import mavlink

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link

#: ArduPilot's SERVOn_FUNCTION Actuator1..6: the outputs DO_SET_ACTUATOR drives.
ACTUATOR_FUNCTIONS = frozenset(range(184, 190))


def handle(fc: FlightController, msg: Any, _link: Link) -> int:
    m = fc.mcfg
    set_index = msg.param7
    if not math.isfinite(set_index):
        fc.bad("nonfinite_param", f"DO_SET_ACTUATOR param7 {set_index}")
        return mavlink.MAV_RESULT_DENIED
    if round(set_index) != m.actuator_set:
        return mavlink.MAV_RESULT_ACCEPTED  # another actuator set: nothing of ours moves
    fc.got_command = True  # answered (even refused): the lockstep frame is not held
    if fc.params.function(m.servo_number) not in SET_SERVO_FUNCTIONS | ACTUATOR_FUNCTIONS:
        fc.stats["cmd_set_actuator_refused"] += 1
        return mavlink.MAV_RESULT_FAILED
    fc.stats["cmd_set_actuator"] += 1
    values = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
    value = values[m.actuator_index - 1]
    if math.isnan(value):
        return mavlink.MAV_RESULT_ACCEPTED  # NaN: leave this actuator unchanged
    if math.isinf(value):
        fc.bad("nonfinite_param", f"DO_SET_ACTUATOR value {value}")
        return mavlink.MAV_RESULT_DENIED
    if not -1.0 <= value <= 1.0:
        fc.bad("normalized_out_of_range", f"DO_SET_ACTUATOR value {value:g}")
    fc.apply_fin(fc.pwm.normalized_to_angle(value), "actuator")
    return mavlink.MAV_RESULT_ACCEPTED
