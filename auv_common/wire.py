"""MAVLink 2 on the wire, shared by the service and the simulator: one implementation of each.

The dialect (:data:`mavlink`), the frame checksum and packing (:func:`frame_crc`,
:func:`pack_frame`, :class:`Encoder`), the receive fast path (:func:`whole_frames` cuts a
datagram of whole frames from the headers' length bytes, :func:`decode_plain` decodes a
type without arrays or strings into the message pymavlink would return,
:func:`decode_frame` / :func:`decode_datagram` fall back to pymavlink, :func:`frame_span`
bounds one receive turn), connection strings (:func:`parse_url`), parameter ids
(:func:`param_id_text`, :func:`param_id_bytes`) and ArduPilot's ``SERVOn_FUNCTION`` numbers
(:data:`SET_SERVO_FUNCTIONS`). Why a fast path: every message of a lockstep frame is decoded
before the elevator command can leave, and pymavlink's general code costs about a third
more per message for these. The bytes and messages are pymavlink's own (tested in
``tests/service/test_link_decode.py`` and ``tests/sitl/test_endpoint_wire.py``); unsigned
frames only: signing goes through pymavlink.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

# ------------------------------------------------------------------------- framing
HEADER_V2 = struct.Struct("<BBBBBBBHB")  # magic, len, flags x2, seq, sysid, compid, msgid
V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # 10 header bytes + 2 CRC bytes
_MCRF4XX = getattr(mavlink, "mcrf4xx", None)  # fastcrc's C CRC, when pymavlink has it


_EXTRA_BYTE = tuple(bytes((i,)) for i in range(256))  # crc_extra as a byte, made once


def _crc_fast(data: bytes, crc_extra: int) -> int:
    return int(_MCRF4XX(_EXTRA_BYTE[crc_extra], _MCRF4XX(data, 0xFFFF)))  # type: ignore[misc]


def _crc_slow(data: bytes, crc_extra: int) -> int:
    crc = x25crc(data)
    crc.accumulate(_EXTRA_BYTE[crc_extra])
    return int(crc.crc)


# frame_crc(data, crc_extra): MAVLink's CRC-16/MCRF4XX over ``data`` (a frame after its
# magic byte, up to the CRC) and ``crc_extra``: with pymavlink's fastcrc function when there
# is one, else its x25crc (the same checksum). Bound once: it runs for every frame.
frame_crc = _crc_fast if _MCRF4XX is not None else _crc_slow


def pack_frame(
    msg_id: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int
) -> bytes:
    """One unsigned MAVLink 2 frame of an already packed ``payload``: the payload's
    trailing zero bytes cut (at least one byte stays, as MAVLink 2 requires), the header
    with these ids and sequence number, the CRC with ``crc_extra``. The bytes pymavlink's
    ``msg.pack(mav)`` writes."""
    body = payload.rstrip(b"\0") or b"\0"
    header = HEADER_V2.pack(
        mavlink.PROTOCOL_MARKER_V2, len(body), 0, 0, seq, sysid, compid,
        msg_id & 0xFFFF, msg_id >> 16,
    )  # fmt: skip
    data = header[1:] + body
    return header[:1] + data + frame_crc(data, crc_extra).to_bytes(2, "little")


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
    """Packs messages as system ``sysid`` / component ``compid`` with one sequence counter,
    from each pymavlink class's wire layout (its ``unpacker`` struct, field ``orders`` and
    ``crc_extra``) without building message, header and CRC objects (pymavlink's
    ``msg.pack(mav)`` does, about 5 us a message). Unsigned frames only."""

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
        frame = pack_frame(
            layout.msg_id, layout.crc_extra, payload, self.seq, self.sysid, self.compid
        )
        self.seq = (self.seq + 1) & 0xFF
        return frame


# ------------------------------------------------------------------------- receiving
def frame_span(data: bytes, max_frames: int, max_bytes: int) -> tuple[int, int]:
    """(bytes, frames) of the longest prefix of ``data`` holding at most ``max_frames``
    MAVLink frames and ``max_bytes`` bytes, cut at a frame boundary, found from the length
    bytes of the headers alone (nothing is decoded). Bytes that cannot start a frame count
    as one frame per run up to the next start byte (the parser skips them that way)."""
    pos, frames, n = 0, 0, len(data)
    while pos < n and frames < max_frames:
        start = data[pos]
        if start == mavlink.PROTOCOL_MARKER_V2:
            if pos + 3 > n:
                size = n - pos
            else:
                signed = data[pos + 2] & mavlink.MAVLINK_IFLAG_SIGNED
                size = mavlink.HEADER_LEN_V2 + data[pos + 1] + 2
                size += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0
        elif start == mavlink.PROTOCOL_MARKER_V1:
            size = mavlink.HEADER_LEN_V1 + data[pos + 1] + 2 if pos + 2 <= n else n - pos
        else:
            nexts = [i for i in (data.find(b"\xfd", pos), data.find(b"\xfe", pos)) if i >= 0]
            # junk can be cut anywhere: a long run is cut at the budget (progress is kept)
            size = min((min(nexts) if nexts else n) - pos, max(1, max_bytes - pos))
        if pos + size > max_bytes:
            break
        pos += size
        frames += 1
    return min(pos, n), frames


def whole_frames(data: bytes) -> list[tuple[int, int]] | None:
    """(start, end) of each frame when ``data`` is nothing but whole MAVLink 2 frames with
    known header flags, as a vehicle's datagram is; None for anything else (a stray byte,
    MAVLink 1, a frame cut short), which the byte-wise parser then takes."""
    spans: list[tuple[int, int]] = []
    pos, n = 0, len(data)
    while pos < n:
        if data[pos] != mavlink.PROTOCOL_MARKER_V2 or pos + 3 > n:
            return None
        flags = data[pos + 2]
        if flags & ~mavlink.MAVLINK_IFLAG_SIGNED:
            return None  # unknown incompat flags: the parser reports them
        end = pos + mavlink.HEADER_LEN_V2 + data[pos + 1] + 2
        end += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if flags else 0
        if end > n:
            return None
        spans.append((pos, end))
        pos = end
    return spans


def cut(data: bytes, spans: list[tuple[int, int]]) -> list[bytes]:
    """The frames of ``data`` at ``spans`` (from :func:`whole_frames`)."""
    return [data[a:b] for a, b in spans]


def _plain(cls: Any) -> bool:
    """Whether pymavlink decodes message class ``cls`` without arrays or strings."""
    return sum(cls.lengths) == len(cls.lengths) and not set(cls.unpacker.format) & set("cs")


# Message classes decode_plain takes (no array or string fields), by message id.
PLAIN_TYPES: dict[int, Any] = {i: cls for i, cls in mavlink.mavlink_map.items() if _plain(cls)}


def decode_plain(frame: bytes) -> Any:
    """One whole unsigned MAVLink 2 frame of a message type without arrays or strings,
    decoded into the message pymavlink's ``MAVLink.decode`` returns (the same class,
    fields and attributes), or None where this path does not apply: signed or unknown
    header flags, an id it does not take, a CRC that does not match. The caller then
    hands the frame to pymavlink, which also names what is wrong."""
    if frame[2]:
        return None
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    cls = PLAIN_TYPES.get(msg_id)
    if cls is None:
        return None
    crc = frame[-2] | frame[-1] << 8
    if frame_crc(frame[1:-2], cls.crc_extra) != crc:
        return None
    unpacker = cls.unpacker
    payload = frame[10:-2]
    if len(payload) < unpacker.size:  # MAVLink 2 cuts the payload's trailing zero bytes
        payload += bytes(unpacker.size - len(payload))
    values = unpacker.unpack(payload[: unpacker.size])
    msg = cls(*[values[i] for i in cls.orders])
    buf = bytearray(frame)
    msg._signed = False
    msg._msgbuf = buf
    msg._payload = buf[6:-2]  # as pymavlink sets it (from offset 6 in MAVLink 2 too)
    msg._crc = crc
    msg._header = mavlink.MAVLink_header(
        msg_id, 0, frame[3], frame[1], frame[4], frame[5], frame[6]
    )
    return msg


def decode_robust(parser: Any, frame: bytes) -> Any:
    """One whole frame as pymavlink's robust parser decodes it: an error becomes a
    ``BAD_DATA`` message naming it (counted in ``parser.total_receive_errors``)."""
    try:
        return parser.decode(bytearray(frame))
    except mavlink.MAVError as exc:
        parser.total_receive_errors += 1
        return mavlink.MAVLink_bad_data(bytearray(frame), exc.message)


def decode_datagram(parser: Any, data: bytes) -> list[Any]:
    """The messages of one unsigned datagram (``BAD_DATA``/``UNKNOWN_n`` objects for bad
    ones), as ``parser.parse_buffer`` gives them: whole MAVLink 2 frames one by one
    (:func:`decode_plain`, else pymavlink's decode), anything else through
    ``parse_buffer``, which leaves the bytes of a frame cut short in ``parser`` (the caller
    checks ``parser.buf_len()``)."""
    spans = whole_frames(data) if parser.buf_len() == 0 else None
    if spans is None:
        return parser.parse_buffer(data) or []
    return [decode_plain(f) or decode_robust(parser, f) for f in cut(data, spans)]


# ------------------------------------------------------------------ connection strings
@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: str  # udpin | udpout | tcp | tcpin | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


def parse_url(url: str, baud: int = 115200) -> Endpoint:
    """Parse a pymavlink-style connection string; a ValueError says what was wrong.

    ``udpin:HOST:PORT`` (or ``udp:``), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
    ``tcpin:HOST:PORT``, ``/dev/ttyXXX[,BAUD]`` (or ``serial:/dev/...``, ``COMn``); a
    listening form may leave HOST empty (all interfaces) and take port 0 (the OS picks)."""
    text = url.strip()
    for prefix, kind in (
        ("udpin:", "udpin"),
        ("udp:", "udpin"),
        ("udpout:", "udpout"),
        ("tcpin:", "tcpin"),
        ("tcp:", "tcp"),
    ):
        if text.startswith(prefix):
            host, sep, port_text = text[len(prefix) :].rpartition(":")
            listens = kind in ("udpin", "tcpin")
            lowest = 0 if listens else 1  # 0: the OS picks a port
            if not sep:
                raise ValueError(f"connection {url!r}: expected {prefix}HOST:PORT")
            if not port_text.isdigit():
                raise ValueError(
                    f"connection {url!r}: port {port_text!r} is not a number "
                    f"(expected {prefix}HOST:PORT)"
                )
            if not lowest <= int(port_text) <= 65535:
                raise ValueError(
                    f"connection {url!r}: port {int(port_text)} is outside {lowest}..65535"
                )
            if not host and not listens:
                raise ValueError(
                    f"connection {url!r}: no host to {'connect' if kind == 'tcp' else 'send'} "
                    f"to (expected {prefix}HOST:PORT)"
                )
            return Endpoint(kind, host=host or "0.0.0.0", port=int(port_text))
    if text.startswith("serial:"):
        text = text[len("serial:") :]
    if text.startswith("/") or text.upper().startswith("COM"):
        device, sep, baud_text = text.partition(",")
        if sep:
            if not baud_text.isdigit():
                raise ValueError(f"connection {url!r}: baud {baud_text!r} is not a number")
            baud = int(baud_text)
        return Endpoint("serial", device=device, baud=baud)
    raise ValueError(
        f"connection {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT or a serial device path"
    )


# ------------------------------------------------------------------------- parameters
PARAM_ID_LEN = 16  # PARAM_VALUE / PARAM_SET / PARAM_REQUEST_READ param_id: char[16]


def param_id_text(raw: Any) -> str:
    """A ``param_id`` as text (pymavlink gives str or bytes, NUL-padded to 16)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\0", 1)[0]


def param_id_bytes(name: str) -> bytes:
    """A parameter name as the ``param_id`` field carries it (ASCII; pymavlink pads it)."""
    return name.encode("ascii")


# ArduPilot's SERVOn_FUNCTION numbers (SRV_Channel::Aux_servo_function_t).
SERVO_FUNCTION_RANGE = (-1.0, 200.0)  # the values ArduPilot takes (-1 GPIO)
MOTOR1_FUNCTION = 33
# For RC passthrough of input n: RCINn = 50 + n.
RCIN_BASE = 50
# The functions that let MAV_CMD_DO_SET_SERVO drive an output on ArduPilot
# (AP_ServoRelayEvents): disabled, RC passthrough, sprayer pump/spinner, gripper, RCIN1-16.
SET_SERVO_FUNCTIONS: frozenset[int] = frozenset({0, 1, 22, 23, 28, *range(51, 67)})
