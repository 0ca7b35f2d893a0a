"""MAVLink FTP (``FILE_TRANSFER_PROTOCOL``) of a component: its parameters as a file.

MAVProxy and QGroundControl read a component's parameters as ``@PARAM/param.pck``
(ArduPilot's ``AP_Filesystem_Param``) first and fall back to ``PARAM_REQUEST_LIST`` only
after their FTP requests time out. This module serves that file as ArduPilot does, from a
snapshot taken at ``OpenFileRO`` (``ReadFile``, ``BurstReadFile`` of at most
:data:`BURST_PACKETS` packets), in the format MAVProxy's ``param_ftp`` decoder reads with
the values and order ``PARAM_VALUE`` carries, and refuses everything else at once with a
NAK, so a ground station never waits for a time-out; ``PARAM_SET`` stays the one way to
change a value. A request repeated byte for byte gets the same reply again, and each
sender has a request budget. Trust checks (signing, allowed sysids) are the caller's,
before a request gets here; the service (:mod:`autopilot.gcs`) and the simulator's flight
controller (``sitl/handlers/file_transfer_protocol.py``) use the same server. The opcodes
and their answers: design §6.3.
"""

from __future__ import annotations

import struct
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

from auv_common.rate_limit import RateLimit
from auv_common.wire import mavlink, param_id_bytes

# Opcodes (mavlink.io/en/services/ftp.html, ArduPilot's GCS_FTP)
OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_LIST_DIRECTORY = 3
OP_OPEN_FILE_RO = 4
OP_READ_FILE = 5
OP_CREATE_FILE = 6
OP_WRITE_FILE = 7
OP_REMOVE_FILE = 8
OP_CREATE_DIRECTORY = 9
OP_REMOVE_DIRECTORY = 10
OP_OPEN_FILE_WO = 11
OP_TRUNCATE_FILE = 12
OP_RENAME = 13
OP_CALC_FILE_CRC32 = 14
OP_BURST_READ_FILE = 15
OP_LIST_DIRECTORY_WITH_TIME = 16
OP_ACK = 128
OP_NAK = 129
# NAK error codes
ERR_FAIL = 1
ERR_INVALID_SESSION = 4
ERR_NO_SESSIONS_AVAILABLE = 5
ERR_END_OF_FILE = 6
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, ofs
PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL.payload
MAX_DATA = PAYLOAD_LEN - HEADER.size  # 239
PARAM_FILE = "@PARAM/param.pck"
HEADER_PCK = struct.Struct("<HHH")  # magic, parameters in the file, parameters in all
PCK_MAGIC = 0x671B
PCK_FLOAT = 4  # param.pck type code of a float (1 int8, 2 int16, 3 int32, 4 float)
PCK_TYPES = {  # MAV_PARAM_TYPE -> (param.pck type code, value format)
    mavlink.MAV_PARAM_TYPE_INT8: (1, "<b"),
    mavlink.MAV_PARAM_TYPE_INT16: (2, "<h"),
    mavlink.MAV_PARAM_TYPE_INT32: (3, "<i"),
    mavlink.MAV_PARAM_TYPE_REAL32: (PCK_FLOAT, "<f"),
}
SESSIONS_MAX = 4  # open sessions per sender
BURST_PACKETS = 32  # packets of one BurstReadFile answer (7.6 kB)
REQUEST_RATE_HZ = 50.0  # FTP requests a sender may make, on average...
REQUEST_BURST = 100  # ... and at once
_REFUSED = {
    OP_LIST_DIRECTORY: ERR_FILE_NOT_FOUND,
    OP_LIST_DIRECTORY_WITH_TIME: ERR_FILE_NOT_FOUND,
    OP_CALC_FILE_CRC32: ERR_FILE_NOT_FOUND,
    OP_CREATE_FILE: ERR_FAIL,
    OP_WRITE_FILE: ERR_FAIL,
    OP_REMOVE_FILE: ERR_FAIL,
    OP_CREATE_DIRECTORY: ERR_FAIL,
    OP_REMOVE_DIRECTORY: ERR_FAIL,
    OP_OPEN_FILE_WO: ERR_FAIL,
    OP_TRUNCATE_FILE: ERR_FAIL,
    OP_RENAME: ERR_FAIL,
}

Reply = tuple[int, int, int, int, bytes]  # opcode, size, burst_complete, offset, data


def pack_params(
    names: Sequence[str], values: Sequence[float], types: Sequence[int] | None = None
) -> bytes:
    """``@PARAM/param.pck`` of these parameters, in this order: each name is stored as the
    length it shares with the previous one and its new suffix, then its value as its
    ``MAV_PARAM_TYPE`` (``types``; INT8, INT16, INT32 or REAL32, all REAL32 when None)."""
    out = bytearray(HEADER_PCK.pack(PCK_MAGIC, len(names), len(names)))
    last = b""
    kinds = [mavlink.MAV_PARAM_TYPE_REAL32] * len(names) if types is None else types
    for name, value, ptype in zip(names, values, kinds, strict=True):
        raw = param_id_bytes(name)
        if not 1 <= len(raw) <= 16:
            raise ValueError(f"parameter name {name!r}: 1..16 characters")
        common = 0
        while common < min(len(last), len(raw) - 1, 15) and last[common] == raw[common]:
            common += 1
        suffix = raw[common:]
        code, fmt = PCK_TYPES.get(ptype, (PCK_FLOAT, "<f"))
        out += bytes((code, common | ((len(suffix) - 1) << 4)))
        out += suffix + struct.pack(fmt, value if code == PCK_FLOAT else round(value))
        last = raw
    return bytes(out)


class ParamFtp:
    """The FTP server of one component: ``handle`` a request, replies through ``send``."""

    def __init__(
        self,
        send: Callable[[Any], Any],
        param_file: Callable[[], bytes],
        stats: Counter[str] | None = None,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.send = send
        self._now = now  # the request budgets' clock (injectable for tests)
        self.param_file = param_file
        self.stats: Counter[str] = stats if stats is not None else Counter()
        self._sessions: dict[tuple[int, int, int], bytes] = {}  # (sysid, compid, session)
        self._last: dict[tuple[int, int], tuple[bytes, list[Any]]] = {}  # retry cache
        self._budgets: dict[tuple[int, int], RateLimit] = {}

    def handle(self, msg: Any, send: Callable[[Any], Any] | None = None) -> None:
        """Answer one FILE_TRANSFER_PROTOCOL request addressed to this component (through
        ``send`` when given: the link it came on, else :attr:`send`)."""
        send = send or self.send
        payload = bytes(msg.payload)
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        self.stats["ftp_requests"] += 1
        if len(payload) < HEADER.size:
            self.stats["ftp_bad_request"] += 1
            return
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(payload)
        request = payload[: HEADER.size + min(size, MAX_DATA)]
        last = self._last.get(sender)
        if last is not None and last[0] == request:
            self.stats["ftp_repeated"] += 1  # the client's retry: the same answer again
            for reply in last[1]:
                send(reply)
            return
        budget = self._budgets.get(sender)
        if budget is None:
            budget = self._budgets[sender] = RateLimit(REQUEST_RATE_HZ, REQUEST_BURST, self._now)
        if not budget.allow():
            self.stats["ftp_over_budget"] += 1
            return
        data = payload[HEADER.size : HEADER.size + min(size, MAX_DATA)]
        replies = [
            self._message(sender, seq, session, opcode, r)
            for r in self._answer(sender, session, opcode, size, offset, data)
        ]
        self._last[sender] = (request, replies)
        for reply in replies:
            send(reply)

    # ------------------------------------------------------------------ opcodes
    def _answer(
        self, sender: tuple[int, int], session: int, opcode: int, size: int, offset: int,
        data: bytes,
    ) -> list[Reply]:  # fmt: skip
        key = (*sender, session)
        if opcode == OP_OPEN_FILE_RO:
            return [self._open(key, data)]
        if opcode in (OP_READ_FILE, OP_BURST_READ_FILE):
            content = self._sessions.get(key)
            if content is None:
                self.stats["ftp_invalid_session"] += 1
                return [_nak(ERR_INVALID_SESSION)]
            chunk = min(size, MAX_DATA) if size else MAX_DATA
            if opcode == OP_READ_FILE:
                part = content[offset : offset + chunk]
                if not part:
                    return [_nak(ERR_END_OF_FILE, offset)]
                self.stats["ftp_bytes"] += len(part)
                return [(OP_ACK, len(part), 0, offset, part)]
            return self._burst(content, offset, chunk)
        if opcode == OP_TERMINATE_SESSION:
            self._sessions.pop(key, None)
            return [(OP_ACK, 0, 0, 0, b"")]
        if opcode == OP_RESET_SESSIONS:
            for k in [k for k in self._sessions if k[:2] == sender]:
                del self._sessions[k]
            return [(OP_ACK, 0, 0, 0, b"")]
        self.stats["ftp_refused"] += 1
        return [_nak(_REFUSED.get(opcode, ERR_UNKNOWN_COMMAND))]

    def _open(self, key: tuple[int, int, int], data: bytes) -> Reply:
        path = data.split(b"\0", 1)[0].decode("ascii", errors="replace").split("?", 1)[0]
        if path != PARAM_FILE:
            self.stats["ftp_not_found"] += 1
            return _nak(ERR_FILE_NOT_FOUND)
        open_here = [k for k in self._sessions if k[:2] == key[:2] and k != key]
        if len(open_here) >= SESSIONS_MAX:
            self.stats["ftp_no_session"] += 1
            return _nak(ERR_NO_SESSIONS_AVAILABLE)
        content = self.param_file()  # a snapshot: one consistent table per transfer
        self._sessions[key] = content
        self.stats["ftp_opened"] += 1
        return (OP_ACK, 4, 0, 0, struct.pack("<I", len(content)))

    def _burst(self, content: bytes, offset: int, chunk: int) -> list[Reply]:
        out: list[Reply] = []
        for i in range(BURST_PACKETS):
            at = offset + i * chunk
            part = content[at : at + chunk]
            if not part:
                out.append(_nak(ERR_END_OF_FILE, at, burst_complete=1))
                break
            last = len(part) < chunk or i == BURST_PACKETS - 1
            out.append((OP_ACK, len(part), int(last), at, part))
            self.stats["ftp_bytes"] += len(part)
            if len(part) < chunk:
                break
        return out

    def _message(
        self, sender: tuple[int, int], seq: int, session: int, req_opcode: int, reply: Reply
    ) -> Any:
        opcode, size, burst_complete, offset, data = reply
        head = HEADER.pack(
            (seq + 1) & 0xFFFF, session, opcode, size, req_opcode, burst_complete, 0, offset
        )
        body = (head + data).ljust(PAYLOAD_LEN, b"\0")
        return mavlink.MAVLink_file_transfer_protocol_message(0, sender[0], sender[1], body)


def _nak(error: int, offset: int = 0, burst_complete: int = 0) -> Reply:
    return (OP_NAK, 1, burst_complete, offset, bytes((error,)))
