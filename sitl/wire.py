"""MAVLink 2 framing for the SITL's hot path, from pymavlink's own message definitions.

pymavlink's ``msg.pack(mav)`` builds a message object, a header object and a CRC
object per message: about 5 us each, a quarter of a lockstep frame. The SITL
sends the same few message types every frame, so :class:`Encoder` packs straight
from each pymavlink class's wire layout (its ``unpacker`` struct, field
``orders`` and ``crc_extra``) with pymavlink's CRC, and strips trailing zero
bytes as MAVLink 2 requires. The bytes are identical to pymavlink's (tested);
unsigned frames only (the SITL does not sign).

:func:`decode_datagram` is the matching input fast path: a datagram that holds
exactly one unsigned MAVLink 2 frame goes straight to pymavlink's ``decode``
(CRC checked); anything else goes through the full ``parse_buffer`` parser.
"""

from __future__ import annotations

import os
import struct
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC_SEED = 0xFFFF


def _crc_slow(data: bytes, seed: int) -> int:
    crc = mavlink.x25crc()
    crc.crc = seed
    crc.accumulate(data)
    return int(crc.crc)


# pymavlink's own CRC-16/MCRF4XX: the fastcrc function it imports when installed.
_crc = getattr(mavlink, "mcrf4xx", None) or _crc_slow
_V2_OVERHEAD = 12  # 10 header bytes + 2 CRC bytes


class _Layout:
    """Wire layout of one message type: payload struct, field -> wire order, CRC extra."""

    __slots__ = ("crc_extra", "lengths", "msg_id", "struct", "wire_order")

    def __init__(self, cls: Any) -> None:
        self.msg_id: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.struct: struct.Struct = cls.unpacker
        # decode() does field[i] = wire[orders[i]]; packing needs wire[k] = field[j].
        inverse = [0] * len(cls.orders)
        for field_index, wire_index in enumerate(cls.orders):
            inverse[wire_index] = field_index
        self.wire_order: tuple[int, ...] = tuple(inverse)
        # numeric array fields (FILE_TRANSFER_PROTOCOL.payload): their element counts by
        # field, None for a message without any (the fast path)
        arrays = any(n != 1 for n in cls.lengths)
        if arrays and any(t == "char" for t in cls.fieldtypes):
            raise ValueError(f"{cls.msgname}: char arrays are not supported by the fast encoder")
        self.lengths: tuple[int, ...] | None = tuple(cls.lengths) if arrays else None

    def values(self, fields: tuple[Any, ...]) -> list[Any]:
        """The struct's values in wire order, an array field's elements in line (zero
        padded to its length)."""
        if self.lengths is None:
            return [fields[j] for j in self.wire_order]
        out: list[Any] = []
        for j in self.wire_order:
            n = self.lengths[j]
            if n == 1:
                out.append(fields[j])
            else:
                items = list(fields[j])[:n]
                out.extend(items + [0] * (n - len(items)))
        return out


class Encoder:
    """Packs messages as system ``sysid`` / component ``compid`` with one sequence counter."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self._layouts: dict[type, _Layout] = {}

    def pack(self, cls: Any, *fields: Any) -> bytes:
        """One MAVLink 2 frame of message class ``cls`` with ``fields`` in declared order."""
        layout = self._layouts.get(cls)
        if layout is None:
            layout = self._layouts[cls] = _Layout(cls)
        missing = len(layout.wire_order) - len(fields)
        if missing > 0:  # trailing MAVLink 2 extension fields left out: zero, as pymavlink
            fields = fields + (0,) * missing
        if layout.lengths is None:  # the fast path: every message the SITL streams
            payload = layout.struct.pack(*[fields[j] for j in layout.wire_order])
        else:
            payload = layout.struct.pack(*layout.values(fields))
        payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 truncation, at least one byte
        msg_id = layout.msg_id
        header = _HEADER.pack(
            mavlink.PROTOCOL_MARKER_V2,
            len(payload),
            0,
            0,
            self.seq,
            self.sysid,
            self.compid,
            msg_id & 0xFFFF,
            msg_id >> 16,
        )
        self.seq = (self.seq + 1) & 0xFF
        body = header[1:] + payload
        crc = _crc(body + bytes((layout.crc_extra,)), _CRC_SEED)
        return header[:1] + body + crc.to_bytes(2, "little")


def decode_datagram(parser: Any, data: bytes) -> list[Any] | None:
    """Messages in ``data`` (``BAD_DATA``/``UNKNOWN_n`` objects for bad ones), as parse_buffer.

    Leaves ``parser`` with any bytes of an incomplete trailing frame (the caller
    checks ``parser.buf_len()`` for truncation).
    """
    if (
        len(data) >= _V2_OVERHEAD
        and data[0] == mavlink.PROTOCOL_MARKER_V2
        and data[2] == 0
        and len(data) == _V2_OVERHEAD + data[1]
    ):
        try:
            return [parser.decode(bytearray(data))]
        except mavlink.MAVError as exc:
            return [mavlink.MAVLink_bad_data(data, exc.message)]
    return parser.parse_buffer(data)
