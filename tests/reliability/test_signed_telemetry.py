"""Vehicle telemetry to a signing service: unsigned or wrong-key frames are not flown unless
configured (the real ``autopilot run`` against auv-sitl, :mod:`tests.support.signed_link`)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from auv_common import record
from auv_lab.processes import children, free_udp_port
from tests.support.flight import commands_out_of_limits, service_counters
from tests.support.signed_link import (
    KEY,
    PASSPHRASE,
    WRONG_KEY,
    Hub,
    key_file,
    service,
    sitl,
)


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(60)
def test_vehicle_telemetry_must_be_signed_unless_configured(tmp_path: Path, reliability) -> None:
    """Unsigned (or wrongly signed) telemetry never reaches the controller: the stale-data
    failsafe holds the safe elevator; ``accept_unsigned_telemetry`` admits unsigned only."""
    kf = key_file(tmp_path, (PASSPHRASE + "\n").encode())
    cases = [  # (hub re-signs with, accept_unsigned_telemetry, expect control)
        (None, False, False),
        (WRONG_KEY, True, False),
        (None, True, True),
        (KEY, False, True),
    ]
    results = []
    received: list[int] = []
    for i, (resign, accept, expect) in enumerate(cases):
        run = tmp_path / f"run{i}"
        run.mkdir()
        with children(run / "logs") as started:
            sitl_port = free_udp_port()
            hub = Hub(sitl_port, resign_key=resign)
            try:
                svc = service(
                    started, run, hub.port,
                    {"target_depth_m": 5.0, "link": {"signing_key_file": str(kf),
                     "accept_unsigned_telemetry": accept}},
                )  # fmt: skip
                sitl(started, run, sitl_port, duration_s=4.0)
                time.sleep(4.5)
            finally:
                hub.close()
            for child in reversed(started):
                child.stop()
        c = service_counters(svc)
        rec = record.read(run / "autopilot.jsonl")
        control = sum(r["mode"] == "control" for r in rec)
        dropped = sum(v for k, v in c["service"].items() if k.endswith("_telemetry"))
        received.append(c["link"].get("rx_msgs", 0))
        results.append((expect, control, dropped, rec))
    for expect, control, dropped, rec in results:
        if expect:
            assert control > 40 and dropped == 0, (control, dropped)
        else:
            assert control == 0 and dropped > 100, (control, dropped)
            assert all(r["elevator_cmd_rad"] == 0.0 for r in rec)  # trim: the safe position
    injected = sum(d for e, _, d, _ in results if not e)
    reliability.add(
        "security: unsigned/wrong-key telemetry",
        inputs_tried=sum(received),
        faults_injected=injected,
        survived=all((c > 40) == e for e, c, _, _ in results),
        commands_out_of_limits=sum(commands_out_of_limits(rec) for *_, rec in results),
        note=f"{injected} untrusted vehicle messages dropped (safe elevator throughout); "
        "signed, or unsigned when allowed: controlled",
    )
