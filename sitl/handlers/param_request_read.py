"""PARAM_REQUEST_READ: one parameter by name (param_index -1) or by index, as PARAM_VALUE.

An unknown name or index is counted (``bad_param``) and not answered, as ArduPilot.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from auv_common.wire import param_id_text
from sitl.streams import param_value

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link


def handle(fc: FlightController, msg: Any, link: Link) -> None:
    if not fc.for_us(msg.target_system, msg.target_component):
        fc.stats["rx_not_for_us"] += 1
        return
    table = fc.params
    if msg.param_index >= 0:
        if msg.param_index >= len(table):
            fc.bad("bad_param", f"PARAM_REQUEST_READ index {msg.param_index}")
            return
        name = table.names[msg.param_index]
    else:
        name = param_id_text(msg.param_id)
        if table.get(name) is None:
            fc.bad("bad_param", f"PARAM_REQUEST_READ unknown {name!r}")
            return
    fc.stats["param_requests"] += 1
    fc.emit(param_value.build(fc, name), only=link)
