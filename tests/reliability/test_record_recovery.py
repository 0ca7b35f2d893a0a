"""A full disk cuts the flight record's last row; the next run on the same path goes on
after the last complete row. ``autopilot run`` in lockstep against ``auv-sitl``: the disk
filling up is a file-size limit (``RLIMIT_FSIZE``, ``SIGXFSZ`` ignored, as a full card
makes ``write()`` stop short and then fail), the second run has none."""

from __future__ import annotations

import sys

import pytest

from auv_common.record import read
from auv_lab.processes import service_argv, start
from tests.support.flight import write_config

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

HOLD = """\
initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
"""
LIMIT_B = 30_000  # the "disk" holds this much: about 45 rows
# exec the service with the limit set: write() stops short at it, then fails (EFBIG)
FULL_DISK = (
    "import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
    "n = int(sys.argv[1]); resource.setrlimit(resource.RLIMIT_FSIZE, (n, n)); "
    "os.execvp(sys.argv[2], sys.argv[2:])"
)


def test_a_restart_after_a_full_disk_never_appends_to_the_cut_row(rig) -> None:
    path = rig.tmp / "flight.jsonl"
    cfg = write_config(rig.tmp / "svc.yaml", {"target_depth_m": 5.0})
    argv = service_argv(cfg, f"udpout:127.0.0.1:{rig.sitl_port}", clock="vehicle",
                        record_path=path)  # fmt: skip
    runs = []
    for n, wrap in enumerate(([sys.executable, "-c", FULL_DISK, str(LIMIT_B)], [])):
        truth = rig.tmp / f"truth-{n}.jsonl"
        sitl = rig.sitl(rig.scenario(HOLD, duration=15.0, name=f"hold{n}"), truth=truth,
                        name=f"sitl-{n}")  # fmt: skip
        svc = start(rig.started, f"svc-{n}", [*wrap, *argv], rig.tmp)
        sitl.wait(60)
        assert rig.stop(svc) == 0, svc.output()[-3000:]
        stats = rig.sitl_stats(sitl)
        tail = [r for r in read(truth) if r["t_s"] >= 10.0]
        runs.append((svc, stats, max(abs(r["depth_m"] - 5.0) for r in tail)))
        if n == 0:
            data = path.read_bytes()
            assert len(data) == LIMIT_B and not data.endswith(b"\n")  # the cut row
    (full, stats0, worst0), (again, stats1, worst1) = runs
    # the full disk: reported, and control went on (a command every frame, depth held)
    log0 = rig.service_log(full)
    assert any(ev.get("event") == "flight record write failed" for ev in log0), log0[-5:]
    assert rig.service_counters(full)["service"]["record_error"] >= 1
    assert stats0["cmd_set_servo"] == stats0["frames"] and worst0 < 0.1
    # the restart removed the cut row before writing, and said so
    cut = [ev for ev in rig.service_log(again) if "cut last row" in ev.get("event", "")]
    assert len(cut) == 1 and 0 < cut[0]["bytes"] < 1000, cut
    assert path.read_bytes().endswith(b"\n")
    rows = read(path)  # a cut last line does not make the whole file unreadable
    assert rows.cut_lines == []
    # every complete row of the first run, then one row per frame of the second
    assert len(rows) == data.count(b"\n") + stats1["frames"], (len(rows), stats1["frames"])
    second = rows[data.count(b"\n") :]
    assert [r["t_s"] for r in second] == sorted(r["t_s"] for r in second)
    assert all(r["mode"] == "control" for r in second[10:]) and worst1 < 0.1
