"""MAV_CMD_DO_SET_MODE: param1 base mode, param2 custom mode (ArduSub's mode number).

As ArduPilot (GCS_MAVLINK::_set_mode_common): only a base mode with
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED selects a mode, which must be one of ArduSub's
(:data:`~sitl.flight_controller.ARDUSUB_MODES`; another number: MAV_RESULT_FAILED, as a
refused ``set_mode``, with ArduPilot's STATUSTEXT "No such mode N"); any other base mode
is MAV_RESULT_DENIED. The HEARTBEAT's
``custom_mode`` reports the new mode from its next message; SURFACE (9) is an ascent with
the fin at trim (:meth:`~sitl.flight_controller.FlightController.set_mode`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from sitl.flight_controller import ARDUSUB_MODES, mavlink
from sitl.streams import statustext

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link


def handle(fc: FlightController, msg: Any, link: Link) -> int:
    base, custom = msg.param1, msg.param2
    if not math.isfinite(base) or not math.isfinite(custom):
        fc.bad("nonfinite_param", f"DO_SET_MODE({base}, {custom})")
        return mavlink.MAV_RESULT_DENIED
    if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        fc.stats["cmd_set_mode_refused"] += 1
        return mavlink.MAV_RESULT_DENIED
    mode = round(custom)
    if mode != custom or mode not in ARDUSUB_MODES:
        fc.stats["cmd_set_mode_refused"] += 1
        fc.log_once("set_mode_unknown", "DO_SET_MODE custom mode %g is no ArduSub mode", custom)
        fc.emit(statustext.build(fc, f"No such mode {custom:g}"), link)
        return mavlink.MAV_RESULT_FAILED
    fc.stats["cmd_set_mode"] += 1
    fc.set_mode(mode)
    return mavlink.MAV_RESULT_ACCEPTED
