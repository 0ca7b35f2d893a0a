"""PARAM_SET: change one parameter; answered with PARAM_VALUE on every link, as ArduPilot.

A refused value (unknown name, non-finite, out of range, MIN < TRIM < MAX broken)
is counted (``bad_param``) and answered with the unchanged value when the name
is known. A change to the elevator output's SERVOn_MIN/MAX/TRIM/REVERSED takes
effect for the next command.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from auv_common.wire import param_id_text
from sitl.fc_params import ParamError
from sitl.streams import param_value

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link

log = logging.getLogger("sitl.endpoint")


def handle(fc: FlightController, msg: Any, link: Link) -> None:
    if not fc.for_us(msg.target_system, msg.target_component):
        fc.stats["rx_not_for_us"] += 1
        return
    name = param_id_text(msg.param_id)
    try:
        fc.params.set(name, float(msg.param_value))
    except ParamError as exc:
        fc.bad("bad_param", f"PARAM_SET {exc}")
        if fc.params.get(name) is not None:
            fc.emit(param_value.build(fc, name), only=link)
        return
    fc.stats["param_sets"] += 1
    fc.pwm = fc.params.elevator_pwm()
    log.info("t=%.3f s: parameter %s set to %g", fc.sim.time_s, name, fc.params.params[name].value)
    fc.emit(param_value.build(fc, name))
