"""The parameter table in docs/parameters.md is the one the service serves (no drift)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.e2e
def test_documented_parameter_table_matches_autopilot_params() -> None:
    table = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "params"],
        cwd=ROOT, capture_output=True, text=True, timeout=60, check=True,
    ).stdout.strip()  # fmt: skip
    doc = (ROOT / "docs" / "parameters.md").read_text(encoding="utf-8")
    assert table.startswith("| MAVLink name |")
    assert table in doc, "docs/parameters.md parameter table is stale: paste `autopilot params`"
