"""Reliability figures: each test reports what it tried and what survived; the table is
printed at the end of the run (``make reliability``, and inside ``make test``).

A test takes the ``reliability`` fixture and calls ``reliability.add(...)`` with the
figures it *measured* (and asserts on them itself). The rows are also written to
``runs/reliability.json`` for the README and CI logs.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_ROWS: list[Row] = []


@dataclass(frozen=True)
class Row:
    """One reliability check: what was thrown at the system and what came out."""

    check: str
    inputs_tried: int = 0
    faults_injected: int = 0
    survived: bool = False
    commands_out_of_limits: int = 0
    records_lost: int = 0
    note: str = ""


class Reliability:
    """Collector handed to tests."""

    def add(self, check: str, **figures: object) -> Row:
        row = Row(check=check, **figures)  # type: ignore[arg-type]
        _ROWS.append(row)
        return row


@pytest.fixture
def reliability() -> Reliability:
    return Reliability()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not _ROWS:
        return
    tr = terminalreporter
    tr.section("reliability summary")
    tr.write_line(
        f"{'check':<40} {'inputs':>9} {'faults':>7} {'survived':>9} "
        f"{'out-of-limit':>13} {'lost':>5}"
    )
    for r in _ROWS:
        tr.write_line(
            f"{r.check:<40} {r.inputs_tried:>9} {r.faults_injected:>7} "
            f"{'yes' if r.survived else 'NO':>9} {r.commands_out_of_limits:>13} {r.records_lost:>5}"
            + (f"  {r.note}" if r.note else "")
        )
    totals = (
        sum(r.inputs_tried for r in _ROWS),
        sum(r.faults_injected for r in _ROWS),
        sum(r.commands_out_of_limits for r in _ROWS),
        sum(r.records_lost for r in _ROWS),
    )
    tr.write_line(
        f"{'total':<40} {totals[0]:>9} {totals[1]:>7} "
        f"{sum(r.survived for r in _ROWS):>4}/{len(_ROWS):<4} {totals[2]:>13} {totals[3]:>5}"
    )
    out = ROOT / "runs" / "reliability.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps([asdict(r) for r in _ROWS], indent=2) + "\n", encoding="utf-8")
