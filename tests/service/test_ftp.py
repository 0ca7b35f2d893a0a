"""auv_common/ftp.py on its own: the packed parameter file as MAVProxy's decoder reads it,
bursts of a large file, and what a flood of requests can make it send."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from auv_common import ftp


def _request(opcode: int, *, seq: int = 0, session: int = 1, size: int | None = None,
             offset: int = 0, data: bytes = b"", sysid: int = 255) -> Any:  # fmt: skip
    head = ftp.HEADER.pack(seq, session, opcode, len(data) if size is None else size,
                           0, 0, 0, offset)  # fmt: skip
    msg = mavlink.MAVLink_file_transfer_protocol_message(
        0, 1, 191, (head + data).ljust(ftp.PAYLOAD_LEN, b"\0")
    )
    frame = msg.pack(mavlink.MAVLink(None, sysid, 190))
    return mavlink.MAVLink(None, 0, 0).decode(bytearray(frame))


def _reply(msg: Any) -> dict[str, Any]:
    raw = bytes(msg.payload)
    seq, _, opcode, size, req, burst, _, offset = ftp.HEADER.unpack_from(raw)
    return {"seq": seq, "opcode": opcode, "size": size, "req": req, "burst": burst,
            "offset": offset, "data": raw[12 : 12 + size]}  # fmt: skip


def test_the_packed_table_decodes_with_mavproxys_decoder_names_and_values_intact() -> None:
    names = ["AP_CONTROLLER", "AP_TARGET_M", "LAW_BND_LAYER", "LAW_BND_LAYER2",
             "ABCDEFGHIJKLMNOP", "ABCDEFGHIJKLMNOQ", "X", "XY", "Z"]  # fmt: skip
    values = [1.0, 5.5, 0.2, -3.25, 1e30, -0.0, 7.0, math.pi, math.nan]
    data = ftp.pack_params(names, values)
    assert struct.unpack_from("<HHH", data) == (0x671B, len(names), len(names))
    decoded = ftp_param_decode(data)
    assert decoded is not None
    assert [n.decode() for n, _, _ in decoded.params] == names
    want = [struct.unpack("<f", struct.pack("<f", v))[0] for v in values]  # as REAL32
    got = [v for _, v, _ in decoded.params]
    assert got[:-1] == want[:-1] and math.isnan(got[-1])
    # a 16-character name sharing 15 with the previous one costs 2 + 1 + 4 bytes
    one = len(ftp.pack_params(["ABCDEFGHIJKLMNOP"], [0.0]))
    two = len(ftp.pack_params(["ABCDEFGHIJKLMNOP", "ABCDEFGHIJKLMNOQ"], [0.0, 0.0]))
    assert two - one == 2 + 1 + 4
    with pytest.raises(ValueError, match="1..16 characters"):
        ftp.pack_params(["A" * 17], [0.0])


def test_a_large_file_comes_in_bounded_bursts_and_every_byte_once() -> None:
    content = bytes(range(256)) * 40  # 10,240 bytes: more than one burst
    sent: list[Any] = []
    server = ftp.ParamFtp(sent.append, lambda: content)
    server.handle(_request(ftp.OP_OPEN_FILE_RO, data=b"@PARAM/param.pck"))
    assert struct.unpack("<I", _reply(sent.pop())["data"]) == (len(content),)
    got = bytearray()
    seq, offset = 1, 0
    while True:
        server.handle(_request(ftp.OP_BURST_READ_FILE, seq=seq, size=239, offset=offset))
        burst = [_reply(m) for m in sent]
        sent.clear()
        assert 1 <= len(burst) <= ftp.BURST_PACKETS
        assert all(r["seq"] == seq + 1 and r["req"] == ftp.OP_BURST_READ_FILE for r in burst)
        assert [r["burst"] for r in burst] == [0] * (len(burst) - 1) + [1]
        for r in burst:
            if r["opcode"] == ftp.OP_ACK:
                assert r["offset"] == len(got)
                got += r["data"]
        last = burst[-1]
        if last["opcode"] == ftp.OP_NAK or last["size"] < 239:
            break
        seq, offset = seq + 1, last["offset"] + last["size"]
    assert bytes(got) == content


def test_a_flood_of_requests_is_answered_within_the_senders_budget_only() -> None:
    sent: list[Any] = []
    server = ftp.ParamFtp(sent.append, lambda: b"x" * 5000, now=lambda: 100.0)
    for seq in range(1000):  # at once (the clock stands still), from one sender
        server.handle(_request(ftp.OP_LIST_DIRECTORY, seq=seq, data=b"/"))
    assert len(sent) == ftp.REQUEST_BURST
    assert server.stats["ftp_over_budget"] == 1000 - ftp.REQUEST_BURST
    # another sender has its own budget
    server.handle(_request(ftp.OP_LIST_DIRECTORY, seq=1, data=b"/", sysid=254))
    assert _reply(sent[-1])["opcode"] == ftp.OP_NAK
    # a request too short to hold a header is counted and unanswered
    short = mavlink.MAVLink_file_transfer_protocol_message(0, 1, 191, b"\0" * 251)
    short.payload = b"\1\2\3"
    short._header = mavlink.MAVLink_header(110, srcSystem=255, srcComponent=190)
    n = len(sent)
    server.handle(short)
    assert len(sent) == n and server.stats["ftp_bad_request"] == 1


def test_ftp_requests_go_through_the_gcs_trust_checks_first() -> None:
    """Through :class:`autopilot.gcs.Gcs`: a sender outside ``link.allowed_sysids`` gets
    nothing back (counted), an allowed one its answer; another component's FTP is not
    ours to answer."""
    from autopilot import config as config_mod
    from autopilot.gcs import Gcs, build_params

    sent: list[Any] = []

    class Sink:
        def send(self, msg: Any) -> bool:
            sent.append(msg)
            return True

    cfg = config_mod.from_mapping({"link": {"allowed_sysids": [255]}})

    class Owner:  # what the parameter table publishes (autopilot.live.LiveSettings.state)
        def state(self) -> tuple[Any, bool, float]:
            return cfg, True, 5.0

    gcs = Gcs(Sink(), cfg.link, build_params(cfg), owner=Owner())
    assert gcs.handle(_request(ftp.OP_LIST_DIRECTORY, data=b"/", sysid=77))
    assert sent == [] and gcs.stats["rejected_sysid"] == 1
    assert gcs.handle(_request(ftp.OP_OPEN_FILE_RO, data=b"@PARAM/param.pck", sysid=255))
    (opened,) = map(_reply, sent)
    assert opened["opcode"] == ftp.OP_ACK
    assert struct.unpack("<I", opened["data"]) == (len(gcs.param_file()),)
    decoded = ftp_param_decode(gcs.param_file())
    assert decoded is not None
    assert [n.decode() for n, _, _ in decoded.params] == [p.name for p in gcs.params]
    to_fc = mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, b"\0" * 251)
    frame = to_fc.pack(mavlink.MAVLink(None, 255, 190))
    assert not gcs.handle(mavlink.MAVLink(None, 0, 0).decode(bytearray(frame)))
