"""The console script as a process: a broken config is refused with file, key and bound."""

from __future__ import annotations

import subprocess
import sys

import pytest

from auv_lab.processes import console_script

pytestmark = pytest.mark.e2e


@pytest.mark.timeout(60)
def test_check_config_names_key_and_bound_and_run_refuses(tmp_path) -> None:
    bad = tmp_path / "broken.yaml"
    bad.write_text(
        "tick_hz: 0.5\noutput: {pwm: {limit_deg: 90}}\nfailsafe: {stale_s: 1, bogus_key: 3}\n"
    )
    chk = subprocess.run(
        [*console_script("autopilot"), "check-config", str(bad)],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert chk.returncode == 1
    assert f"{bad}: tick_hz: 0.5 is below the minimum 1" in chk.stderr
    assert f"{bad}: output.pwm.limit_deg: 90 is above the maximum 45" in chk.stderr
    assert f"{bad}: failsafe.bogus_key: unknown key" in chk.stderr
    record = tmp_path / "never.jsonl"
    run = subprocess.run(
        [*console_script("autopilot"), "run", "--config", str(bad), "--record", str(record)],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert run.returncode == 1
    assert "tick_hz: 0.5 is below the minimum 1" in run.stderr
    assert not record.exists()


@pytest.mark.timeout(60)
def test_module_entry_point_checks_the_shipped_config() -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "check-config", "config/autopilot.yaml"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
