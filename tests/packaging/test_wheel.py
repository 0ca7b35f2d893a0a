"""The vehicle install: the wheel, in a fresh venv, without extras, used from another folder.

Builds the wheel from a copy of the source tree (``pip wheel --no-deps``), installs it into
a new venv with no extras (pip takes the dependencies from its configured index/cache),
and from an empty temporary folder runs what a vehicle runs: ``autopilot check-config``
on the shipped default, ``autopilot params | head -3``, ``auv-sitl --help``, a short
``auv-sitl`` flight of a shipped scenario by name and ``autopilot run`` against it; the
lab commands, which say which extra they need; then the systemd unit's own
command lines with the unit's PATH pointed at that venv. The venv must have pyserial and
must not have matplotlib or dask. Prints the install time and the site-packages size.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from auv_common.record import iter_rows
from auv_lab.processes import children, free_udp_port, start, wait_for

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "autopilot.service"
NOT_IN_SOURCE = (".venv", ".git", "runs", "build", "dist", "*.egg-info", "__pycache__")


@dataclass(frozen=True)
class Venv:
    root: Path
    site: Path
    install_s: float
    wheel: Path

    def bin(self, name: str) -> str:
        return str(self.root / "bin" / name)


def _env(**extra: str) -> dict[str, str]:
    """The environment of a process on the vehicle: nothing pointing into the repository."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PYTHONUNBUFFERED="1", **extra)
    return env


def _run(argv: list[str], cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        argv, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Venv:
    """The wheel installed in a fresh venv, built once per test run (xdist workers share
    it: the first one builds under a lock, the others reuse it)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # this run's directory, shared by its workers
    tmp = base / "wheel-venv"
    tmp.mkdir(exist_ok=True)
    with open(tmp / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = tmp / "built.json"
        if not done.exists():
            done.write_text(json.dumps(_build_and_install(tmp)))
        info = json.loads(done.read_text())
    return Venv(Path(info["root"]), Path(info["site"]), info["install_s"], Path(info["wheel"]))


def _build_and_install(tmp: Path) -> dict[str, object]:
    src = tmp / "src"  # a copy: the build leaves nothing in the repository
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(*NOT_IN_SOURCE))
    dist = tmp / "dist"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", str(dist), str(src)],
        capture_output=True, text=True, timeout=300, env=_env(),
    )  # fmt: skip
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    (wheel,) = dist.glob("auv_depth_autopilot-*.whl")
    root = tmp / "opt-autopilot"  # as /opt/autopilot on the vehicle
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True, timeout=120)
    t0 = time.monotonic()
    pip = subprocess.run(
        [str(root / "bin" / "pip"), "install", "--quiet", str(wheel)],
        capture_output=True, text=True, timeout=600, env=_env(),
    )  # fmt: skip
    install_s = time.monotonic() - t0
    assert pip.returncode == 0, pip.stdout[-3000:] + pip.stderr[-3000:]
    (site,) = root.glob("lib/python3*/site-packages")
    return {"root": str(root), "site": str(site), "install_s": install_s, "wheel": str(wheel)}


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    """An empty folder far from the repository, the commands' working directory."""
    away = tmp_path / "somewhere"
    away.mkdir()
    return away


def _site_mb(site: Path) -> float:
    return sum(p.stat().st_size for p in site.rglob("*") if p.is_file()) / 1e6


@pytest.mark.timeout(900)
def test_the_wheel_installs_lean(venv: Venv, folder: Path) -> None:
    size_mb = _site_mb(venv.site)
    print(f"\nwheel install: {venv.install_s:.1f} s, site-packages {size_mb:.0f} MB")
    probe = (
        "import importlib.util as u, json, autopilot, serial; "
        "print(json.dumps({m: u.find_spec(m) is not None for m in "
        "('matplotlib', 'dask', 'distributed', 'serial', 'pymavlink', 'sitl', 'auv_lab')} "
        "| {'autopilot': autopilot.__file__}))"
    )
    done = _run([venv.bin("python"), "-c", probe], folder)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    assert found["serial"] and found["pymavlink"], found
    assert not found["matplotlib"] and not found["dask"] and not found["distributed"], found
    assert found["autopilot"].startswith(str(venv.site)), found  # not the repository's copy
    # the shipped defaults are package data of the wheel, not files of the repository
    names = subprocess.run(
        ["unzip", "-Z1", str(venv.wheel)], capture_output=True, text=True, check=True
    ).stdout.split()
    for name in ("autopilot.yaml", "vehicles/remus100.yaml", "scenarios/paper.yaml"):
        assert f"auv_common/defaults/{name}" in names
    assert size_mb < 250, size_mb  # 316 MB with matplotlib in the base dependencies


@pytest.mark.timeout(900)
def test_the_console_scripts_work_from_any_folder(venv: Venv, folder: Path) -> None:
    done = _run([venv.bin("autopilot"), "default-config", "--path"], folder)
    assert done.returncode == 0, done.stderr
    shipped = Path(done.stdout.strip())
    assert shipped.is_relative_to(venv.site) and shipped.name == "autopilot.yaml", shipped
    done = _run([venv.bin("autopilot"), "check-config", str(shipped)], folder)
    assert done.returncode == 0 and done.stdout.strip().endswith(": OK"), done
    # the copy a vehicle edits: default-config > autopilot.yaml
    own = folder / "autopilot.yaml"
    own.write_text(_run([venv.bin("autopilot"), "default-config"], folder).stdout)
    assert own.read_text() == shipped.read_text()
    assert _run([venv.bin("autopilot"), "check-config", "autopilot.yaml"], folder).returncode == 0

    head = subprocess.run(
        ["bash", "-o", "pipefail", "-c", f"{shlex.quote(venv.bin('autopilot'))} params | head -3"],
        cwd=folder, env=_env(), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert head.returncode == 0 and head.stderr == "", head.stderr  # no BrokenPipe traceback
    lines = head.stdout.splitlines()
    assert len(lines) == 3 and lines[0].startswith("| MAVLink name |"), lines

    done = _run([venv.bin("auv-sitl"), "--help"], folder)
    assert done.returncode == 0 and "--lockstep" in done.stdout, done.stderr
    # a shipped scenario by name; an unknown name lists the shipped ones
    done = _run([venv.bin("auv-sitl"), "--scenario", "nope"], folder)
    assert done.returncode == 2, done
    names = sorted(p.stem for p in (ROOT / "config" / "scenarios").glob("*.yaml"))
    assert f"shipped scenarios: {', '.join(names)})" in done.stderr, done.stderr

    port = free_udp_port()
    with children(folder / "logs") as started:
        sitl = start(
            started, "sitl",
            [venv.bin("auv-sitl"), "--listen", f"udpin:127.0.0.1:{port}", "--duration", "30",
             "--scenario", "paper"],
            folder, extra_env={"PYTHONPATH": ""},
        )  # fmt: skip
        svc = start(
            started, "autopilot",
            [venv.bin("autopilot"), "run", "--connect", f"udpout:127.0.0.1:{port}",
             "--record", str(folder / "flight.jsonl")],
            folder, extra_env={"PYTHONPATH": ""},
        )  # fmt: skip

        def controlling() -> bool:
            rows = _rows(folder / "flight.jsonl")
            return sum(r["mode"] == "control" for r in rows) >= 20  # a second at 20 Hz

        ok = wait_for(controlling, 60, 0.1)
        assert ok, svc.output()[-3000:] + sitl.output()[-2000:]
        svc.signal(signal.SIGTERM)
        assert svc.wait(20) == 0, svc.output()[-3000:]
        assert sitl.poll() is None, sitl.output()[-2000:]  # the vehicle flew on its default
    assert "scenario 'paper'" in sitl.output(), sitl.output()[-2000:]
    log = svc.output()
    assert "Traceback" not in log and "ModuleNotFoundError" not in log, log[-3000:]


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    ("command", "name", "extra"),
    [("auv-experiment", "paper", "report"), ("auv-campaign", "monte-carlo", "campaign")],
)
def test_the_lab_commands_name_the_extra_to_install_and_write_nothing(
    venv: Venv, folder: Path, command: str, name: str, extra: str
) -> None:
    """The lab commands are installed on the vehicle too, but without their extra: one
    line saying which to install, exit 2, nothing written (no runs/ folder)."""
    done = _run([venv.bin(command), name, "--out", "out"], folder)
    assert done.returncode == 2, done
    assert done.stdout == "" and "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, lines
    assert f"pip install 'auv-depth-autopilot[{extra}]'" in lines[0], lines
    assert list(folder.iterdir()) == [], list(folder.iterdir())


def _rows(path: Path) -> list[dict[str, object]]:
    return list(iter_rows(path)) if path.exists() else []


def _unit_settings() -> list[tuple[str, str]]:
    """(key, value) of every setting of the unit file, in order (keys may repeat)."""
    out = []
    for line in UNIT.read_text().splitlines():
        if line and not line.startswith(("#", "[")) and "=" in line:
            key, value = line.split("=", 1)
            out.append((key.strip(), value.strip()))
    return out


@pytest.mark.timeout(900)
def test_the_systemd_unit_runs_the_wheel_install(venv: Venv, tmp_path: Path) -> None:
    """The unit's ExecStartPre/ExecStart, with its PATH pointed at the wheel's venv (the
    README's ``/opt/autopilot``) and its directories at temporary ones, do what the
    service does on the vehicle: check the config, then fly and write the record.
    (``systemd-analyze verify`` of the unit is in tests/reliability/test_watchdog.py.)"""
    settings = _unit_settings()
    svc = dict(settings)  # ExecStartPre and ExecStart appear once each
    path_value = next(v[5:] for k, v in settings if k == "Environment" and v.startswith("PATH="))
    assert path_value.split(":")[0] == "/opt/autopilot/bin", path_value
    conf_dir, state_dir = tmp_path / "etc-autopilot", tmp_path / "var-lib-autopilot"
    conf_dir.mkdir()
    state_dir.mkdir()
    # the README's install step: default-config > /etc/autopilot/autopilot.yaml, then edit
    # link.connect (here a free loopback port instead of the serial port)
    text = _run([venv.bin("autopilot"), "default-config"], tmp_path).stdout
    port = free_udp_port()
    data = yaml.safe_load(text)
    data["link"]["connect"] = f"udpout:127.0.0.1:{port}"
    (conf_dir / "autopilot.yaml").write_text(yaml.safe_dump(data))
    env = _env(
        PATH=path_value.replace("/opt/autopilot/bin", str(venv.root / "bin")),
        CONFIGURATION_DIRECTORY=str(conf_dir),
        STATE_DIRECTORY=str(state_dir),
    )

    def argv(key: str) -> list[str]:
        line = svc[key]
        line = re.sub(r"\$\{(\w+)\}", lambda m: env[m.group(1)], line)
        return shlex.split(line)

    pre = subprocess.run(
        argv("ExecStartPre"), cwd=state_dir, env=env, capture_output=True, text=True, timeout=60
    )
    assert pre.returncode == 0, pre.stderr
    with children(tmp_path / "logs") as started:
        sitl = start(
            started, "sitl", [venv.bin("auv-sitl"), "--listen", f"udpin:127.0.0.1:{port}"],
            tmp_path, extra_env={"PYTHONPATH": ""},
        )  # fmt: skip
        child = start(started, "unit", argv("ExecStart"), state_dir, extra_env=env)

        def flying() -> bool:
            files = list(state_dir.glob("flight-*.jsonl"))
            return bool(files) and sum(r["mode"] == "control" for r in _rows(files[0])) >= 20

        assert wait_for(flying, 60, 0.1), child.output()[-3000:] + sitl.output()[-2000:]
        child.signal(signal.SIGTERM)
        assert child.wait(20) == 0, child.output()[-3000:]
