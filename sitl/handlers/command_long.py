"""COMMAND_LONG: dispatch by MAV_CMD to one module each, then COMMAND_ACK to the sender.

Commands not addressed to this flight controller are counted and not acked; an
unknown command is acked UNSUPPORTED quietly, as ArduSub does for the many
commands ground stations probe for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from sitl.flight_controller import mavlink
from sitl.handlers import (
    do_set_actuator,
    do_set_mode,
    do_set_servo,
    get_message_interval,
    request_message,
    set_message_interval,
)
from sitl.streams import command_ack

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link

CommandHandler = Callable[["FlightController", Any, "Link"], int]

COMMANDS: dict[int, CommandHandler] = {
    mavlink.MAV_CMD_DO_SET_SERVO: do_set_servo.handle,
    mavlink.MAV_CMD_DO_SET_MODE: do_set_mode.handle,
    mavlink.MAV_CMD_DO_SET_ACTUATOR: do_set_actuator.handle,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval.handle,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval.handle,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message.handle,
}


def handle(fc: FlightController, msg: Any, link: Link) -> None:
    if not fc.for_us(msg.target_system, msg.target_component):
        fc.stats["rx_not_for_us"] += 1
        return
    cmd = msg.command
    command = COMMANDS.get(cmd)
    if command is not None:
        result = command(fc, msg, link)
    else:
        fc.stats["cmd_unsupported"] += 1
        fc.log_once(
            "cmd_unsupported",
            "MAV_CMD %d not supported (acked UNSUPPORTED; further ones counted)",
            cmd,
        )
        result = mavlink.MAV_RESULT_UNSUPPORTED
    if fc.mcfg.command_acks:  # the command_acks test knob: a flight controller that never acks
        fc.emit(command_ack.build(fc, msg, result), only=link)
