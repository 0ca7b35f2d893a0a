"""The service's tick path against a minimal client, on the same ``auv-sitl --lockstep``.

Lockstep (300 s of the ``hold`` scenario, 20 Hz frames; quick: 60 s): pairs of runs,
alternately ``autopilot run --clock vehicle`` (config/autopilot.yaml as deployed) and
:mod:`bench.minimal_client`, each on a fresh SITL, timed by the SITL from its first client
message to its exit; the ratio is the median of the pairs (target <= 1.5). Printed with
it: the extra wall per tick, real-time factors, lockstep timeouts, the CPU per tick of
each process (which load disturbs much less than the wall ratio), and that nothing was
dropped to get there (record rows against ticks, status and heartbeat messages per
second). Real time (50 Hz, 25 s after 5 s of warm-up): the service's and the SITL's CPU
share of one core. docs/bench.md has the figures.

Run: ``python bench/lockstep_vs_minimal.py [--quick] [--baseline TREE]``; ``--baseline``
puts another revision's service (``git archive REV | tar -x -C TREE``) first in every
pair. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import yaml

from auv_common.record import FIELDS
from auv_lab.processes import (
    Child,
    children,
    free_udp_port,
    service_argv,
    sitl_argv,
    start,
    udpout,
)
from bench import Row, minimal_client
from bench.sitl_lockstep import sitl_stats

ROOT = Path(__file__).resolve().parents[1]
SERVICE_CONFIG = ROOT / "config" / "autopilot.yaml"
HOLD = ROOT / "config" / "scenarios" / "hold.yaml"
PAIRS = 3
CLOCK_STARTED = "scenario clock started"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _write_yaml(path: Path, source: Path, **changes: Any) -> Path:
    """``source`` with its top-level keys ``changes`` replaced, written to ``path``."""
    body = yaml.safe_load(source.read_text(encoding="utf-8"))
    body.update(changes)
    path.write_text(yaml.safe_dump(body, sort_keys=False), encoding="utf-8")
    return path


def service_rates(config: Path, vehicle_clock: bool) -> list[tuple[int, float]]:
    """The SET_MESSAGE_INTERVAL requests the service sends with ``config`` (id, interval us)."""
    from autopilot.config import load
    from autopilot.telemetry import Telemetry

    cfg = load(str(config))
    tel = Telemetry(cfg.telemetry, cfg.output.pwm, cfg.link.vehicle_system, 1)
    return [(r.msg_id, float(r.interval_us)) for r in tel.requests(cfg.tick_hz, vehicle_clock)]


def _start_sitl(kids: list[Child], tmp: Path, port: int, scenario: Path, lockstep: bool) -> Child:
    argv = sitl_argv(port, scenario, lockstep=lockstep, log_level="INFO")
    sitl = start(kids, "sitl", argv, tmp)
    time.sleep(0.5)  # let it bind (the client's first message starts the scenario clock)
    return sitl


def _clock_started(output: str) -> float:
    """Wall time (time.time()) of the SITL's "scenario clock started" log line."""
    for line in output.splitlines():
        if CLOCK_STARTED in line:
            stamp, ms = line[:19], int(line[20:23])  # logging's asctime: local, milliseconds
            return time.mktime(time.strptime(stamp, "%Y-%m-%d %H:%M:%S")) + ms / 1000.0
    raise RuntimeError(f"the SITL never started its scenario clock:\n{output}")


def _service_exit_counters(output: str) -> dict[str, Any]:
    """The counters of the service's "stopped" log line (JSON logs: stdout is not a TTY)."""
    for line in reversed(output.splitlines()):
        if '"stopped"' in line:
            return dict(json.loads(line))
    raise RuntimeError(f"the service logged no 'stopped' line:\n{output[-2000:]}")


def _loop(
    kind: str, tmp: Path, scenario: Path, sim_s: float, tree: Path | None = None
) -> dict[str, float]:
    """One lockstep run with ``kind`` ("service" or "minimal"); wall from the SITL's view.

    ``tree``: run the service of that source tree (another revision, on PYTHONPATH) with
    its own config/autopilot.yaml; the SITL is always this tree's."""
    port = free_udp_port()
    config = (tree or ROOT) / "config" / "autopilot.yaml"
    env = {"PYTHONPATH": str(tree)} if tree else None
    record = tmp / "flight.jsonl"
    record.unlink(missing_ok=True)
    with children(tmp) as kids:
        sitl = _start_sitl(kids, tmp, port, scenario, lockstep=True)
        if kind == "service":
            argv = service_argv(config, udpout(port), clock="vehicle", record_path=record)
        else:
            rates = service_rates(SERVICE_CONFIG, vehicle_clock=True)
            hb_s = 1.0 / _gcs(SERVICE_CONFIG)["heartbeat_hz"]
            argv = minimal_client.argv(port, rates, full_parse=True, heartbeat_s=hb_s)
        client = start(kids, kind, argv, tmp, env)
        # CPU seconds of both processes from (about) the scenario start: polled, so up to a
        # poll period of loop work is missed; the SITL's end figure comes from its rusage.
        deadline = time.monotonic() + 60.0
        while CLOCK_STARTED not in sitl.output() and time.monotonic() < deadline:
            time.sleep(0.002)
        c0, s0 = _cpu_s(client.pid), _cpu_s(sitl.pid)
        r0 = _children_cpu_s()
        sitl.wait(timeout_s=sim_s + 120.0)
        t_end = time.time()
        sitl_cpu = _children_cpu_s() - r0 - s0
        client_cpu = _cpu_s(client.pid) - c0
        wall = t_end - _clock_started(sitl.output())
        stats = sitl_stats(sitl.output())
        out: dict[str, float] = {
            "wall_s": wall,
            "frames": float(stats.get("frames", 0)),
            "timeouts": float(stats.get("lockstep_timeouts", -1)),
            "client_cpu_s": client_cpu,
            "sitl_cpu_s": sitl_cpu,
        }
        if kind == "service":
            code = client.stop()
            if code != 0:
                raise RuntimeError(f"autopilot exited {code}:\n{client.output()[-2000:]}")
            counters = _service_exit_counters(client.output())
            rows = [json.loads(line) for line in record.read_text().splitlines() if line]
            complete = sum(1 for r in rows if tuple(r) == FIELDS)
            ticks = int(counters["ticks"])
            out.update(
                ticks=float(ticks),
                record_rows=float(len(rows)),
                record_complete=float(complete),
                status_per_s=(counters["link"]["tx_msgs"] - ticks) / wall,
            )
        else:
            client.wait(timeout_s=10.0)
            got = minimal_client.result(client.output())
            if not got:
                raise RuntimeError(f"minimal client printed no result:\n{client.output()}")
    return out


def _gcs(config: Path) -> dict[str, float]:
    from autopilot.config import load

    g = load(str(config)).gcs
    return {"heartbeat_hz": g.heartbeat_hz, "status_hz": g.status_hz}


def _children_cpu_s() -> float:
    """User + system CPU seconds of this process's waited-for children so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (stat fields 14, 15)


def cpu_share(
    tmp: Path,
    warm_s: float,
    window_s: float,
    tick_hz: float = 50.0,
    tree: Path | None = None,
    label: str = "",
) -> list[Row]:
    """Real time at ``tick_hz`` (telemetry at 50 Hz): CPU share of one core, service and SITL
    (``tree``: the service of another source tree, as in :func:`_loop`)."""
    port = free_udp_port()
    tmp.mkdir(parents=True, exist_ok=True)
    scenario = _write_yaml(tmp / "hold-rt.yaml", HOLD, duration_s=warm_s + window_s + 30.0)
    source = (tree or ROOT) / "config" / "autopilot.yaml"
    config = _write_yaml(tmp / "autopilot-50hz.yaml", source, tick_hz=tick_hz)
    env = {"PYTHONPATH": str(tree)} if tree else None
    record = tmp / "rt.jsonl"
    with children(tmp) as kids:
        sitl = _start_sitl(kids, tmp, port, scenario, lockstep=False)
        argv = service_argv(config, udpout(port), clock="wall", record_path=record)
        svc = start(kids, "service-rt", argv, tmp, env)
        time.sleep(warm_s)
        t0, c0, s0 = time.monotonic(), _cpu_s(svc.pid), _cpu_s(sitl.pid)
        time.sleep(window_s)
        t1, c1, s1 = time.monotonic(), _cpu_s(svc.pid), _cpu_s(sitl.pid)
        code = svc.stop()
        if code != 0:
            raise RuntimeError(f"autopilot exited {code}:\n{svc.output()[-2000:]}")
        counters = _service_exit_counters(svc.output())
    wall = t1 - t0
    tag = f"rt{tick_hz:g} {window_s:g}s{label}"
    return [
        Row(f"{tag} service CPU share of one core", 100.0 * (c1 - c0) / wall, "%"),
        Row(f"{tag} SITL CPU share of one core", 100.0 * (s1 - s0) / wall, "%"),
        Row(f"{tag} service CPU per tick", 1e3 * (c1 - c0) / (wall * tick_hz), "ms"),
        Row(f"{tag} missed ticks (whole run)", float(counters["clock"].get("missed_ticks", 0)), ""),
    ]


def lockstep_pairs(
    tmp: Path, sim_s: float, pairs: int = PAIRS, baseline: Path | None = None
) -> list[Row]:
    """``pairs`` interleaved (service, minimal) lockstep runs: each pair's figures, the median.

    With ``baseline`` (a source tree of another revision) each pair starts with a run of
    that tree's service, so before and after are measured side by side on the same load."""
    scenario = _write_yaml(tmp / "hold-long.yaml", HOLD, duration_s=sim_s)
    rows: list[Row] = []
    ratios: list[float] = []
    diffs_ms: list[float] = []
    cpu_ratios: list[float] = []
    base_ratios: list[float] = []
    for i in range(1, pairs + 1):
        base = None
        if baseline is not None:
            base = _loop("service", tmp / f"pair{i}-baseline", scenario, sim_s, baseline)
        svc = _loop("service", tmp / f"pair{i}-service", scenario, sim_s)
        mini = _loop("minimal", tmp / f"pair{i}-minimal", scenario, sim_s)
        if base is not None:
            base_ratios.append(base["wall_s"] / mini["wall_s"])
            rows += [
                Row(f"pair {i} baseline service loop wall", base["wall_s"], "s"),
                Row(f"pair {i} baseline ratio service/minimal", base_ratios[-1], "x"),
                Row(
                    f"pair {i} baseline service CPU per tick",
                    1e3 * base["client_cpu_s"] / base["frames"],
                    "ms",
                ),
            ]
        ratio = svc["wall_s"] / mini["wall_s"]
        ratios.append(ratio)
        loop_cpu = (svc["sitl_cpu_s"] + svc["client_cpu_s"]) / (
            mini["sitl_cpu_s"] + mini["client_cpu_s"]
        )
        cpu_ratios.append(loop_cpu)
        diffs_ms.append(1e3 * (svc["wall_s"] - mini["wall_s"]) / max(1.0, svc["frames"]))
        p = f"pair {i}"
        rows += [
            Row(f"{p} service loop wall", svc["wall_s"], "s"),
            Row(f"{p} minimal loop wall", mini["wall_s"], "s"),
            Row(f"{p} ratio service/minimal", ratio, "x", "<= 1.5"),
            Row(f"{p} extra wall per tick", diffs_ms[-1], "ms"),
            Row(f"{p} service CPU per tick", 1e3 * svc["client_cpu_s"] / svc["frames"], "ms"),
            Row(f"{p} minimal CPU per tick", 1e3 * mini["client_cpu_s"] / mini["frames"], "ms"),
            Row(
                f"{p} SITL CPU per tick (service run)",
                1e3 * svc["sitl_cpu_s"] / svc["frames"],
                "ms",
            ),
            Row(
                f"{p} SITL CPU per tick (minimal run)",
                1e3 * mini["sitl_cpu_s"] / mini["frames"],
                "ms",
            ),
            Row(f"{p} loop CPU ratio (SITL+service)/(SITL+minimal)", loop_cpu, "x"),
            Row(f"{p} service real-time factor", sim_s / svc["wall_s"], "x"),
            Row(f"{p} minimal real-time factor", sim_s / mini["wall_s"], "x"),
            Row(
                f"{p} lockstep timeouts (service, minimal)",
                svc["timeouts"] + mini["timeouts"],
                "count",
                "0",
            ),
            Row(f"{p} record rows / ticks", svc["record_rows"] / max(1.0, svc["ticks"]), "", "1"),
            Row(f"{p} record rows with every field", svc["record_complete"], "rows"),
            Row(f"{p} status+heartbeat msgs per wall s", svc["status_per_s"], "msg/s"),
        ]
    g = _gcs(SERVICE_CONFIG)
    expected = 14 * g["status_hz"] + g["heartbeat_hz"]  # NAMED_VALUE_FLOAT: 14 names a batch
    rows += [
        Row(
            f"median of {pairs} pairs: ratio service/minimal",
            statistics.median(ratios),
            "x",
            "<= 1.5",
        ),
        Row(f"median of {pairs} pairs: extra wall per tick", statistics.median(diffs_ms), "ms"),
        Row(f"median of {pairs} pairs: loop CPU ratio", statistics.median(cpu_ratios), "x"),
        Row("status+heartbeat msgs per wall s expected", expected, "msg/s"),
    ]
    if base_ratios:
        rows.append(
            Row(f"median of {pairs} pairs: baseline ratio", statistics.median(base_ratios), "x")
        )
    return rows


def run(quick: bool = False, baseline: Path | None = None) -> list[Row]:
    """Lockstep pairs (300 s of hold; quick 60 s) and the 50 Hz real-time CPU share
    (``baseline``: the same for another revision's source tree, side by side)."""
    window_s = 8.0 if quick else 25.0
    with tempfile.TemporaryDirectory(prefix="bench-vs-minimal-") as d:
        tmp = Path(d)
        rows = lockstep_pairs(tmp, 60.0 if quick else 300.0, baseline=baseline)
        if baseline is not None:
            rows += cpu_share(tmp / "rt-base", 5.0, window_s, tree=baseline, label=" baseline")
        rows += cpu_share(tmp / "rt", 5.0, window_s)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="60 s lockstep runs, 8 s CPU window")
    parser.add_argument(
        "--baseline",
        type=Path,
        help="source tree of another revision (e.g. a git archive of main): its service runs "
        "first in every pair, for before/after side by side",
    )
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"load average {load:.2f} (a loaded machine: compare the pairs, not absolute times)")
    for row in run(quick=args.quick, baseline=args.baseline):
        target = f"  (target {row.target})" if row.target else ""
        print(f"{row.name:48s} {row.value:10.3f} {row.unit}{target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
