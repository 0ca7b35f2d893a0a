"""The firmware runner's own parts that need no firmware: the dive cut out of the service's
record, the record clock's bound, instance locks and the command line's errors."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest

from auv_lab.ardusub import RecordTail, dive_record, free_instance
from auv_lab.experiment import main


def _write(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_dive_record_starts_at_the_first_engaged_tick_with_times_from_there(
    tmp_path: Path,
) -> None:
    raw, out = tmp_path / "raw.jsonl", tmp_path / "dive.jsonl"
    rows = [{"t_s": 30.0 + 0.05 * k, "controller": "off" if k < 4 else "asmc", "depth_m": k}
            for k in range(10)]  # fmt: skip
    _write(raw, [*rows[:2], {"bad": "row"}, *rows[2:]])
    assert dive_record(raw, out) == 6
    dive = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["t_s"] for r in dive] == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2, 0.25])
    assert dive[0]["depth_m"] == 4 and all(r["controller"] == "asmc" for r in dive)
    _write(raw, rows[:4])
    assert dive_record(raw, out) == 0  # never engaged: nothing to judge


def test_record_tail_finds_the_engaged_tick_and_never_runs_ahead_of_the_record(
    tmp_path: Path,
) -> None:
    path = tmp_path / "rec.jsonl"
    tail = RecordTail(path)
    tail.poll()  # no file yet
    assert tail.engaged_s is None and tail.offset_s == math.inf
    start = time.monotonic()  # the record's t = 0: each row is written at its own time
    with open(path, "w") as f:
        f.write(json.dumps({"t_s": 0.0, "controller": "off"}) + "\n")
        f.flush()
        tail.poll()
        time.sleep(0.06)
        f.write('{"t_s": 0.05, "contr')  # a row half written
        f.flush()
        tail.poll()
        assert tail.engaged_s is None
        f.write('oller": "asmc"}\n')
        f.flush()
        tail.poll()
    assert tail.engaged_s == 0.05
    # the record's t = 0 was at or before `start`: the bound is no earlier than that
    assert tail.offset_s >= start - 1e-6


def test_instances_are_not_handed_out_twice_while_held() -> None:
    n1, lock1 = free_instance()
    n2, lock2 = free_instance()
    with lock1, lock2:
        assert n1 != n2


def test_ardusub_option_names_what_is_missing(monkeypatch, capsys, tmp_path: Path) -> None:
    monkeypatch.delenv("ARDUSUB_SITL", raising=False)
    with pytest.raises(SystemExit) as exc:
        main(["config/scenarios/paper.yaml", "--ardusub"])
    assert exc.value.code == 2
    assert "no PATH given and $ARDUSUB_SITL is not set" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["config/scenarios/paper.yaml", "--ardusub", str(tmp_path / "nope")])
    assert "is not an executable file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["config/scenarios/paper.yaml", "--speedup", "4"])
    assert "--speedup: only with --ardusub" in capsys.readouterr().err
