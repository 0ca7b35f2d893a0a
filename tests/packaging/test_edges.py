"""Small edges of the install and the command line."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from auv_common.settings import ConfigError
from auv_common.shipped import resolve, shipped, shipped_names

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_params_into_head_ends_quietly() -> None:
    cmd = f"{shlex.quote(sys.executable)} -m autopilot.cli params | head -1"
    done = subprocess.run(
        ["bash", "-o", "pipefail", "-c", cmd], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no BrokenPipeError traceback
    assert done.stdout.startswith("| MAVLink name |") and done.stdout.count("\n") == 1


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_mavproxy_files_are_git_ignored() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    names = ["mav.tlog", "mav.tlog.raw", "mav.parm", "mav_1_191.parm", "mav_1_1.parm"]
    done = subprocess.run(
        ["git", "check-ignore", *names], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    assert done.stdout.split() == names, done.stdout + done.stderr


def test_shipped_defaults_are_the_repository_config_files() -> None:
    names = shipped_names()
    config = ROOT / "config"
    on_disk = sorted(p.relative_to(config).as_posix() for p in config.rglob("*.yaml"))
    assert names == on_disk and "autopilot.yaml" in names
    assert (
        shipped("vehicles/remus100.yaml").read_bytes()
        == (ROOT / "config" / "vehicles" / "remus100.yaml").read_bytes()
    )
    with pytest.raises(FileNotFoundError, match=r"nope\.yaml: no such shipped default .*paper"):
        shipped("nope.yaml")


def _in_config(kind: str) -> list[str]:
    """The names of the repository's config/KIND/*.yaml (what the wheel ships)."""
    return sorted(p.stem for p in (ROOT / "config" / kind).glob("*.yaml"))


def test_a_shipped_scenario_vehicle_or_campaign_is_found_by_name_from_any_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # far from config/
    assert resolve("paper", "scenarios") == shipped("scenarios/paper.yaml")
    assert resolve("paper.yaml", "scenarios") == shipped("scenarios/paper.yaml")
    assert resolve("remus100", "vehicles") == shipped("vehicles/remus100.yaml")
    assert resolve("monte-carlo", "campaigns") == shipped("campaigns/monte-carlo.yaml")
    # a file of the same name in the working folder is the user's: it wins
    (tmp_path / "paper.yaml").write_text("name: mine\n")
    assert resolve("paper.yaml", "scenarios") == Path("paper.yaml")
    # neither a file nor a shipped name: the error lists what is shipped
    with pytest.raises(ConfigError) as err:
        resolve("papr", "scenarios")
    assert str(err.value) == (
        "papr: <file>: no such file, and no shipped scenario of that name "
        f"(shipped scenarios: {', '.join(_in_config('scenarios'))})"
    )
    assert "paper" in _in_config("scenarios")
    campaigns = ", ".join(_in_config("campaigns"))
    with pytest.raises(ConfigError, match=f"shipped campaigns: {campaigns}"):
        resolve("sub/monte-carlo.yaml", "campaigns")  # a path is never taken as a name


@pytest.mark.e2e
@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("module", "kind"),
    [("sitl.cli", "scenarios"), ("auv_lab.experiment", "scenarios"),
     ("auv_lab.campaign.cli", "campaigns")],
)  # fmt: skip
def test_an_unknown_name_exits_2_listing_the_shipped_ones_and_writes_nothing(
    tmp_path: Path, module: str, kind: str
) -> None:
    argv = ["--scenario", "papr"] if module == "sitl.cli" else ["papr"]
    done = subprocess.run(
        [sys.executable, "-m", module, *argv],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert done.returncode == 2, done
    assert f"papr: <file>: no such file, and no shipped {kind[:-1]} of that name" in done.stderr
    assert f"(shipped {kind}: " in done.stderr and "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []
