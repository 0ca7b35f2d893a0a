"""A record cut short (the process killed mid-write, a power cut, a full disk): a restart on
the same path never appends to the cut row, and the reader keeps every complete row and
names every cut line."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from autopilot.record import FlightRecord
from auv_common.record import FIELDS, CutLineWarning, json_line, read


def _row(k: int) -> dict:
    row = {f: 0.5 * k for f in FIELDS}
    row.update(t_s=0.05 * k, controller="asmc", mode="control", failsafe_reason="")
    row.update(identifier_change="", input_event="")
    return row


def _lines(k0: int, k1: int) -> str:
    return "".join(json_line(_row(k)) + "\n" for k in range(k0, k1))


def test_a_restart_truncates_a_cut_last_row_before_appending(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    whole = _lines(0, 5)
    cut = json_line(_row(5))[:37]  # the row being written when the process died
    path.write_text(whole + cut)
    rec = FlightRecord(str(path))
    for k in range(6, 9):
        rec.write(_row(k))
    rec.close()
    assert rec.cut_bytes == len(cut)
    text = path.read_text()
    assert text == whole + _lines(6, 9)  # the cut bytes are gone, nothing glued to them
    rows = read(path)
    assert [r["t_s"] for r in rows] == pytest.approx([0.05 * k for k in (0, 1, 2, 3, 4, 6, 7, 8)])
    assert rows.cut_lines == []


def test_a_whole_file_is_left_as_it_is(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    path.write_text(_lines(0, 3))
    rec = FlightRecord(str(path))
    rec.write(_row(3))
    rec.close()
    assert rec.cut_bytes == 0 and path.read_text() == _lines(0, 4)


def test_a_file_without_any_newline_is_emptied(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    path.write_text('{"t_s": 0.0, "dep')
    rec = FlightRecord(str(path))
    rec.write(_row(1))
    rec.close()
    assert rec.cut_bytes == 17 and path.read_text() == _lines(1, 2)


def test_the_reader_keeps_every_complete_row_and_names_each_cut_line(tmp_path: Path) -> None:
    """As an older writer left it: new rows glued to the cut one, and a cut last line."""
    path = tmp_path / "flight.jsonl"
    glued = json_line(_row(3))[:40] + json_line(_row(4))  # cut row + first new row, one line
    path.write_text(_lines(0, 3) + glued + "\n" + _lines(5, 7) + json_line(_row(7))[:20])
    with pytest.warns(CutLineWarning) as caught:
        rows = read(path)
    assert [round(r["t_s"] / 0.05) for r in rows] == [0, 1, 2, 5, 6]
    assert rows.cut_lines == [f"{path}:4", f"{path}:7"]
    assert len(caught) == 2 and "flight.jsonl:4: cut line skipped" in str(caught[0].message)
    assert all(math.isfinite(r["depth_m"]) for r in rows)
