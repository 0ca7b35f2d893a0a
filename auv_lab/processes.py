"""Child processes on loopback: free ports, command lines, children always cleaned up.

Used by the experiment runner, the benchmarks and the end-to-end tests, so that
every place that starts ``auv-sitl`` or ``autopilot`` builds its command line the same
way (:func:`sitl_argv`, :func:`service_argv`) and stops it the same way: SIGTERM to its
process group, a grace period, then SIGKILL.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO

LOOPBACK = "127.0.0.1"


def free_udp_port(host: str = LOOPBACK) -> int:
    """A UDP port on ``host`` that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port on ``host`` that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def console_script(name: str) -> list[str]:
    """argv prefix that runs the installed console script ``name`` of this environment."""
    candidate = Path(sys.executable).with_name(name)
    if candidate.exists():
        return [str(candidate)]
    modules = {
        "auv-sitl": "sitl.cli",
        "autopilot": "autopilot.cli",
        "auv-experiment": "auv_lab.experiment",
    }
    return [sys.executable, "-m", modules[name]]


def sitl_argv(
    port: int,
    scenario: str | Path | None = None,
    *args: str,
    lockstep: bool = False,
    config: str | Path | None = None,
    seed: int | None = None,
    truth: str | Path | None = None,
    log_level: str | None = None,
    host: str = LOOPBACK,
) -> list[str]:
    """``auv-sitl --listen udpin:HOST:PORT``, with a vehicle config (``--config``), a
    scenario, a seed, ``--lockstep``, a ground-truth record (``--record``) and a log level
    when asked, then ``args``."""
    argv = [*console_script("auv-sitl"), "--listen", f"udpin:{host}:{port}"]
    if config is not None:
        argv += ["--config", str(config)]
    if scenario is not None:
        argv += ["--scenario", str(scenario)]
    if seed is not None:
        argv += ["--seed", str(seed)]
    if lockstep:
        argv.append("--lockstep")
    if truth is not None:
        argv += ["--record", str(truth)]
    if log_level is not None:
        argv += ["--log-level", log_level]
    return [*argv, *args]


def service_argv(
    config_path: str | Path,
    connect: str,
    *,
    clock: str = "vehicle",
    record_path: str | Path | None = None,
) -> list[str]:
    """``autopilot run --config CONFIG --connect CONNECT --clock CLOCK [--record PATH]``
    (``clock``: ``vehicle`` against ``auv-sitl --lockstep``, ``wall`` in real time)."""
    argv = [*console_script("autopilot"), "run", "--config", str(config_path)]
    argv += ["--connect", connect, "--clock", clock]
    if record_path is not None:
        argv += ["--record", str(record_path)]
    return argv


def udpout(port: int, host: str = LOOPBACK) -> str:
    """The connection string a client of ``auv-sitl`` on ``port`` uses: ``udpout:HOST:PORT``."""
    return f"udpout:{host}:{port}"


class Child:
    """One started child process with its output going to a log file."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        log_path: Path,
        env: dict[str, str],
        cwd: Path | None = None,
    ):
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        self._log: IO[bytes] = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            self.argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=cwd,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def wait(self, timeout_s: float) -> int:
        """Exit code, waiting at most ``timeout_s`` (raises subprocess.TimeoutExpired)."""
        return self.proc.wait(timeout=timeout_s)

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGTERM the process group, then SIGKILL after ``grace_s``; returns the exit code."""
        if self.proc.poll() is None:
            self.signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.proc.wait(timeout=grace_s)
        self._log.close()
        return int(self.proc.returncode)

    def output(self) -> str:
        """Everything the child printed so far (also after :meth:`stop`)."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(encoding="utf-8", errors="replace")


@contextlib.contextmanager
def children(log_dir: Path) -> Iterator[list[Child]]:
    """A list to start children into (with :func:`start`); all are stopped on the way out."""
    started: list[Child] = []
    log_dir.mkdir(parents=True, exist_ok=True)
    try:
        yield started
    finally:
        for child in reversed(started):
            child.stop()


def start(
    started: list[Child],
    name: str,
    argv: Sequence[str],
    log_dir: Path,
    extra_env: dict[str, str] | None = None,
    cwd: Path | None = None,
) -> Child:
    """Start ``argv`` as child ``name`` (log in ``log_dir/name.log``; in ``cwd`` when given:
    a program that writes files where it runs) and remember it."""
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    if extra_env:
        env.update(extra_env)
    child = Child(name, argv, log_dir / f"{name}.log", env, cwd)
    started.append(child)
    return child


def wait_for(predicate: Callable[[], object], timeout_s: float, interval_s: float = 0.02) -> bool:
    """True once ``predicate()`` is true, False after ``timeout_s`` (for tests and runners)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return bool(predicate())
