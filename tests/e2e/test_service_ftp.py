"""MAVFTP of the service over real UDP: a pymavlink client on the SITL's ``--out`` link
(the SITL routes to the service as an ArduSub does) reads ``@PARAM/param.pck`` as
MAVProxy and QGroundControl do, and gets an immediate NAK for everything else."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from pymavlink import mavutil

from auv_common import ftp
from auv_lab.processes import free_udp_port
from tests.e2e.conftest import scenario_file
from tests.support.flight import service_counters, stop

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]

SERVICE = (1, 191)
HOLD = (
    "name: ftp\nduration_s: 600.0\nnoise: true\n"
    "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n"
)


class FtpClient:
    """A ground station's MAVFTP requests to 1/191, one at a time, and their replies."""

    def __init__(self, port: int) -> None:
        self.mav = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.seq = 0

    def wait_service(self) -> None:
        hb = self.mav.recv_match(
            type="HEARTBEAT",
            blocking=True,
            timeout=30,
            condition=f"HEARTBEAT.get_srcComponent() == {SERVICE[1]}",
        )
        assert hb is not None, "no HEARTBEAT from 1/191"

    def send(
        self, opcode: int, *, session: int = 0, size: int | None = None, offset: int = 0,
        data: bytes = b"", seq: int | None = None,
    ) -> int:  # fmt: skip
        seq = self.seq if seq is None else seq
        self.seq = (seq + 1) & 0xFFFF
        head = ftp.HEADER.pack(seq, session, opcode, len(data) if size is None else size,
                               0, 0, 0, offset)  # fmt: skip
        self.mav.mav.file_transfer_protocol_send(
            0, *SERVICE, list((head + data).ljust(ftp.PAYLOAD_LEN, b"\0"))
        )
        return seq

    def replies(self, seq: int, until_complete: bool = False) -> list[dict[str, Any]]:
        """The replies to request ``seq`` (one, or a burst up to its burst_complete); a
        wait of 10 s is a hang, not a slow machine."""
        out: list[dict[str, Any]] = []
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            m = self.mav.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=0.5)
            if m is None or m.get_srcComponent() != SERVICE[1]:
                continue
            assert (m.target_system, m.target_component) == (255, 190)
            raw = bytes(m.payload)
            fields = ftp.HEADER.unpack_from(raw)
            r = dict(zip(("seq", "session", "opcode", "size", "req_opcode", "burst_complete",
                          "pad", "offset"), fields, strict=True))  # fmt: skip
            r["data"] = raw[ftp.HEADER.size : ftp.HEADER.size + r["size"]]
            if r["seq"] != (seq + 1) & 0xFFFF:
                continue  # a late reply to an earlier request
            out.append(r)
            if not until_complete or r["burst_complete"] or r["opcode"] == ftp.OP_NAK:
                return out
        raise AssertionError(f"no reply to request {seq} within 10 s: {out}")

    def one(self, opcode: int, **kw: Any) -> dict[str, Any]:
        (r,) = self.replies(self.send(opcode, **kw))
        assert r["req_opcode"] == opcode, r
        return r

    def param_values(self) -> dict[str, float]:
        """The table by PARAM_REQUEST_LIST (the fallback path), to compare with."""
        self.mav.mav.param_request_list_send(*SERVICE)
        got: dict[str, float] = {}
        count = None
        end = time.monotonic() + 20.0
        while (count is None or len(got) < count) and time.monotonic() < end:
            m = self.mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is None or m.get_srcComponent() != SERVICE[1]:
                continue
            count = m.param_count
            got[m.param_id] = m.param_value
        assert count is not None and len(got) == count, (count, len(got))
        return got

    def close(self) -> None:
        self.mav.close()


def nak(r: dict[str, Any], error: int) -> bool:
    return r["opcode"] == ftp.OP_NAK and r["data"] == bytes((error,))


def test_param_pck_is_served_as_ardupilot_does_and_the_rest_refused_at_once(
    loop: Any, tmp_path: Path
) -> None:
    gcs_port = free_udp_port()
    scen = scenario_file(tmp_path, HOLD)
    loop.sitl(scen, "--out", f"udpout:127.0.0.1:{gcs_port}", lockstep=False)
    svc = loop.service(config={"target_depth_m": 5.0})
    client = FtpClient(gcs_port)
    try:
        client.wait_service()
        # open as MAVProxy asks for it: the size comes back in the ACK
        name = b"@PARAM/param.pck?withdefaults=1"
        opened = client.one(ftp.OP_OPEN_FILE_RO, session=3, data=name)
        assert opened["opcode"] == ftp.OP_ACK and opened["size"] == 4, opened
        assert opened["session"] == 3
        (size,) = struct.unpack("<I", opened["data"])
        # a burst of 80-byte packets (MAVProxy's default burst size), then what is left
        content = bytearray()
        offset = 0
        while True:
            seq = client.send(ftp.OP_BURST_READ_FILE, session=3, size=80, offset=offset)
            burst = client.replies(seq, until_complete=True)
            for r in burst:
                if r["opcode"] == ftp.OP_ACK:
                    assert r["offset"] == len(content) and 0 < r["size"] <= 80, r
                    content += r["data"]
            last = burst[-1]
            if last["opcode"] == ftp.OP_NAK or last["size"] < 80:
                break
            offset = last["offset"] + last["size"]
        assert len(content) == size, (len(content), size)
        # the file decodes with MAVProxy's own decoder, to what PARAM_VALUE says
        decoded = ftp_param_decode(bytes(content))
        assert decoded is not None and decoded.defaults is None
        by_ftp = {n.decode(): v for n, v, _ in decoded.params}
        by_list = client.param_values()
        assert list(by_ftp) == list(by_list), (list(by_ftp)[:5], list(by_list)[:5])
        assert by_ftp["AP_TARGET_M"] == pytest.approx(5.0)
        for k, v in by_list.items():
            assert by_ftp[k] == pytest.approx(v, rel=1e-6, nan_ok=True), k
        # ReadFile: a piece, and past the end EndOfFile
        piece = client.one(ftp.OP_READ_FILE, session=3, size=50, offset=10)
        assert piece["opcode"] == ftp.OP_ACK and piece["data"] == bytes(content[10:60])
        assert nak(client.one(ftp.OP_READ_FILE, session=3, size=50, offset=size),
                   ftp.ERR_END_OF_FILE)  # fmt: skip
        # a retry of the same request (same seq) gets the same reply again
        seq = client.send(ftp.OP_READ_FILE, session=3, size=20, offset=0)
        (first,) = client.replies(seq)
        client.send(ftp.OP_READ_FILE, session=3, size=20, offset=0, seq=seq)
        (again,) = client.replies(seq)
        assert first == again and first["data"] == bytes(content[:20])
        # everything else: an immediate NAK naming why
        assert nak(client.one(ftp.OP_OPEN_FILE_RO, session=4, data=b"@SYS/uarts.txt"),
                   ftp.ERR_FILE_NOT_FOUND)  # fmt: skip
        assert nak(client.one(ftp.OP_LIST_DIRECTORY, data=b"/"), ftp.ERR_FILE_NOT_FOUND)
        assert nak(client.one(ftp.OP_CREATE_FILE, data=b"@PARAM/param.pck"), ftp.ERR_FAIL)
        assert nak(client.one(ftp.OP_WRITE_FILE, session=3, data=b"x"), ftp.ERR_FAIL)
        assert nak(client.one(99), ftp.ERR_UNKNOWN_COMMAND)
        assert nak(client.one(ftp.OP_READ_FILE, session=7, size=10), ftp.ERR_INVALID_SESSION)
        # the session ends; reading it again is refused
        assert client.one(ftp.OP_TERMINATE_SESSION, session=3)["opcode"] == ftp.OP_ACK
        assert nak(client.one(ftp.OP_READ_FILE, session=3, size=10), ftp.ERR_INVALID_SESSION)
        assert client.one(ftp.OP_RESET_SESSIONS)["opcode"] == ftp.OP_ACK
    finally:
        client.close()
    assert stop(svc) == 0, svc.output()[-3000:]
    gcs = service_counters(svc)["gcs"]
    assert gcs["ftp_opened"] == 1 and gcs["ftp_repeated"] == 1, gcs
    assert gcs["ftp_not_found"] == 1 and gcs["ftp_refused"] == 4, gcs
    assert gcs["ftp_invalid_session"] == 2, gcs
