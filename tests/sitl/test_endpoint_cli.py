"""The auv-sitl command line: exit codes on bad input, clean stops, the ground-truth record."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from auv_lab.processes import children, console_script, free_udp_port
from sitl.config import DEFAULT_CONFIG_PATH
from sitl.simulation import TRUTH_FIELDS
from tests.support.sitl_harness import (
    Client,
    final_stats,
    output,
    start_sitl,
    write_config,
    write_scenario,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(30)]

SHORT = {
    "name": "short",
    "duration_s": 1.0,
    "noise": True,
    "initial": {"depth_m": 5.0},
    "events": [{"time_s": 0.5, "kind": "depth_target", "depth_m": 6.0}],
}


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*console_script("auv-sitl"), "--listen", f"udpin:127.0.0.1:{free_udp_port()}", *args],
        capture_output=True,
        text=True,
        timeout=20,
        check=False,
    )


def test_out_of_range_and_unknown_config_keys_exit_2_naming_file_key_and_bound(
    tmp_path: Path,
) -> None:
    data = yaml.safe_load(Path(DEFAULT_CONFIG_PATH).read_text(encoding="utf-8"))
    data["mavlink"]["frame_hz"] = 0
    data["mavlink"]["servo_numbr"] = 9
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data), encoding="utf-8")
    got = _run("--config", str(bad))
    assert got.returncode == 2
    assert f"{bad}: mavlink.frame_hz: 0 is below the minimum 1" in got.stderr
    assert f"{bad}: mavlink.servo_numbr: unknown key" in got.stderr


def test_frame_rate_that_does_not_divide_the_physics_rate_exits_2(tmp_path: Path) -> None:
    cfg = write_config(tmp_path / "v.yaml", {"frame_hz": 30.0})
    got = _run("--config", str(cfg))
    assert got.returncode == 2
    assert "whole multiple" in got.stderr and str(cfg) in got.stderr


def test_bad_scenario_exits_2_naming_the_event_key(tmp_path: Path) -> None:
    scen = write_scenario(
        tmp_path / "s.yaml",
        dict(SHORT, events=[{"time_s": 0.1, "kind": "depth_target", "depth_m": -3}]),
    )
    got = _run("--scenario", str(scen))
    assert got.returncode == 2
    assert f"{scen}: events[0].depth_m" in got.stderr


def test_bad_url_and_missing_file_exit_2() -> None:
    got = subprocess.run(
        [*console_script("auv-sitl"), "--listen", "tcp:127.0.0.1:5760"],
        capture_output=True,
        text=True,
        timeout=20,
        check=False,
    )
    assert got.returncode == 2 and "udpin:HOST:PORT" in got.stderr
    got = _run("--scenario", "/nonexistent/scenario.yaml")
    assert got.returncode == 2 and "/nonexistent/scenario.yaml: <file>: no such file" in got.stderr
    got = _run("--record", "/nonexistent/dir/truth.jsonl")
    assert got.returncode == 2 and "--record" in got.stderr


def test_runs_as_a_module() -> None:
    got = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=20,
        check=False,
    )
    assert got.returncode == 0 and "--lockstep" in got.stdout


def test_sigterm_while_waiting_exits_0_with_a_stats_line(tmp_path: Path) -> None:
    with children(tmp_path / "logs") as kids:
        child, port = start_sitl(kids, tmp_path / "logs", ["--lockstep"])
        with Client(port) as client:
            client.connect()
            client.frame()
        child.signal(signal.SIGTERM)
        assert child.wait(timeout_s=10.0) == 0, output(child)
        assert final_stats(child)["frames"] == 0


def test_lockstep_scenario_end_exits_by_itself_with_a_flushed_truth_record(
    tmp_path: Path,
) -> None:
    scen = write_scenario(tmp_path / "short.yaml", SHORT)
    record = tmp_path / "truth.jsonl"
    with children(tmp_path / "logs") as kids:
        args = ["--lockstep", "--scenario", str(scen), "--record", str(record), "--seed", "3"]
        child, port = start_sitl(kids, tmp_path / "logs", args)
        frames = 0
        with Client(port) as client:
            client.connect()
            while child.poll() is None and frames < 100:
                try:
                    client.frame(timeout_s=1.0)
                except AssertionError:
                    break
                frames += 1
                client.set_servo(1550)
        assert child.wait(timeout_s=10.0) == 0, output(child)
    assert frames == 20  # 1 s at 20 Hz
    lines = record.read_text(encoding="utf-8").splitlines()
    rows = [json.loads(line) for line in lines]
    assert rows[-1]["stats"]["frames"] == 20
    truth = rows[:-1]
    assert len(truth) == 200  # 1 s of 200 Hz physics steps
    assert set(truth[0]) == set(TRUTH_FIELDS)
    assert truth[-1]["t_s"] == pytest.approx(1.0)
    assert truth[0]["target_depth_m"] is None  # NaN before the first target is written as null
    assert truth[-1]["target_depth_m"] == 6.0
    assert "NaN" not in record.read_text(encoding="utf-8")


def test_a_second_sitl_on_a_port_in_use_exits_1_naming_the_address(tmp_path: Path) -> None:
    """No SO_REUSEADDR: the second vehicle does not start silently and share the traffic."""
    with children(tmp_path / "logs") as kids:
        first, port = start_sitl(kids, tmp_path / "logs")
        with Client(port) as client:
            client.connect()  # the first one is up and bound
        done = subprocess.run(
            [*console_script("auv-sitl"), "--listen", f"udpin:127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=20,
            check=False,
        )
        assert first.proc.poll() is None  # the first one is untouched
    assert done.returncode == 1, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0], lines[0]
