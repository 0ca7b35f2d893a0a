"""Incoming MAVLink messages the simulated ArduSub acts on, one module per message or command.

Each message module defines ``handle(fc, msg, link)``; COMMAND_LONG dispatches
to one module per MAV_CMD, each ``handle(fc, msg, link) -> MAV_RESULT`` (the
COMMAND_LONG module sends the COMMAND_ACK). :data:`MESSAGE_HANDLERS` maps a
message type to its handler; anything else is counted as ignored.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from sitl.handlers import (
    command_long,
    file_transfer_protocol,
    param_request_list,
    param_request_read,
    param_set,
    rc_channels_override,
)

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link

Handler = Callable[["FlightController", Any, "Link"], None]

MESSAGE_HANDLERS: dict[str, Handler] = {
    "COMMAND_LONG": command_long.handle,
    "RC_CHANNELS_OVERRIDE": rc_channels_override.handle,
    "PARAM_REQUEST_LIST": param_request_list.handle,
    "PARAM_REQUEST_READ": param_request_read.handle,
    "PARAM_SET": param_set.handle,
    "FILE_TRANSFER_PROTOCOL": file_transfer_protocol.handle,
}
