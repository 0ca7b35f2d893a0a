"""The firmware runner's own parts that need no firmware: the dive cut out of the service's
record, the record clock's bound, instance locks and the command line's errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from auv_lab.ardusub import dive_record, free_instance
from auv_lab.experiment import main


def _write(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_dive_record_starts_at_the_first_engaged_tick_on_the_dive_clock(
    tmp_path: Path,
) -> None:
    """Wall-clock ticks (t_s from the service's start) beside the firmware's clock (its time
    since boot): the dive's rows with the firmware's clock counted from the dive start."""
    raw, out = tmp_path / "raw.jsonl", tmp_path / "dive.jsonl"
    rows = [
        {"t_s": 3.0 + 0.05 * k, "vehicle_time_s": 27.49 + 0.05 * k,
         "controller": "off" if k < 4 else "asmc", "depth_m": k}
        for k in range(10)
    ]  # fmt: skip
    _write(raw, [*rows[:2], {"bad": "row"}, *rows[2:]])
    assert dive_record(raw, out, dive_vehicle_s=27.62) == 6
    dive = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["vehicle_time_s"] for r in dive] == pytest.approx([0.07, 0.12, 0.17, 0.22,
                                                                 0.27, 0.32])  # fmt: skip
    assert [r["t_s"] for r in dive] == pytest.approx([r["vehicle_time_s"] for r in dive])
    assert dive[0]["depth_m"] == 4 and all(r["controller"] == "asmc" for r in dive)
    _write(raw, rows[:4])
    assert dive_record(raw, out, dive_vehicle_s=27.62) == 0  # never engaged: nothing to judge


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
