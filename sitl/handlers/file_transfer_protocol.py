"""FILE_TRANSFER_PROTOCOL: MAVFTP as ArduSub serves it for parameters, on the asking link.

ArduPilot serves its parameters as the file ``@PARAM/param.pck`` (MAVProxy and
QGroundControl read it first and fall back to PARAM_REQUEST_LIST only after a time-out);
the simulated flight controller serves its table the same way, with each parameter's own
type, and refuses every other request at once. The server is the service's
(:mod:`auv_common.ftp`): one implementation of the protocol.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from auv_common.ftp import ParamFtp, pack_params
from sitl.flight_controller import mavlink

if TYPE_CHECKING:
    from sitl.flight_controller import FlightController
    from sitl.links import Link


def _param_file(fc: FlightController) -> bytes:
    table = fc.params
    return pack_params(
        table.names,
        [float(table.params[n].value) for n in table.names],
        [table.params[n].ptype for n in table.names],
    )


def handle(fc: FlightController, msg: Any, link: Link) -> None:
    if not fc.for_us(msg.target_system, msg.target_component):
        fc.stats["rx_not_for_us"] += 1
        return
    fc.stats["ftp_requests"] += 1
    if fc.ftp is None:
        fc.ftp = ParamFtp(lambda _m: None, lambda: _param_file(fc))

    def send(reply: Any) -> None:
        frame = fc.enc.pack(
            mavlink.MAVLink_file_transfer_protocol_message,
            reply.target_network,
            reply.target_system,
            reply.target_component,
            reply.payload,
        )
        fc.emit(frame, only=link)

    fc.ftp.handle(msg, send)
