"""``autopilot identify`` refuses bad input before anything flies, naming what is wrong."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from autopilot.cli import main


def _run(tmp: Path, *args: str, config: dict | None = None) -> int:
    argv = ["identify", "--connect", "udpout:127.0.0.1:9", "--out", str(tmp / "out.yaml")]
    if config is not None:
        (tmp / "in.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
        argv += ["--config", str(tmp / "in.yaml")]
    return main([*argv, *args])


def test_a_depth_band_above_the_surface_envelope_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, "--depth-m", "1.5") == 1
    err = capsys.readouterr().err
    assert "--depth-m 1.5 - --band-m 1.5 is shallower than failsafe.min_depth_m 0.5" in err
    assert not (tmp_path / "out.yaml").exists()


def test_several_speeds_without_a_speed_sensor_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, "--speeds", "1.0", "1.5") == 1
    assert "--speeds needs a measured speed: telemetry.speed_source is config" in (
        capsys.readouterr().err
    )


def test_a_bad_input_config_is_listed_as_for_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, config={"control": {"vehicle": {"zg_m": 5.0}}}) == 1
    err = capsys.readouterr().err
    assert "control.vehicle.zg_m" in err and "configuration problem" in err
    assert not (tmp_path / "out.yaml").exists()
