"""The e2e mark follows what a test does: a test that starts a process is marked e2e.

Every process the tests start goes through :class:`subprocess.Popen` (``auv-sitl`` and
``autopilot run`` children, command-line runs, asyncio subprocesses) or
:mod:`multiprocessing` (worker pools). Both are watched while a test runs (its fixtures'
set-up and tear-down included); a test that started one without ``@pytest.mark.e2e`` fails
at tear-down, naming itself, so ``-m "not e2e"`` really leaves out every test that starts
a process, and a new test cannot forget the mark.
"""

from __future__ import annotations

import multiprocessing.process
import subprocess
from collections.abc import Iterator
from typing import Any

import pytest

_running: list[pytest.Item] = []
_started: dict[str, str] = {}  # nodeid -> what it started first


def _note(what: str) -> None:
    if _running:
        _started.setdefault(_running[-1].nodeid, what)


_popen_execute_child = subprocess.Popen._execute_child  # type: ignore[attr-defined]
_process_start = multiprocessing.process.BaseProcess.start


def _watched_execute_child(self: subprocess.Popen, args: Any, *rest: Any, **kw: Any) -> Any:
    _note(f"subprocess {args if isinstance(args, str) else ' '.join(map(str, args))[:80]}")
    return _popen_execute_child(self, args, *rest, **kw)


def _watched_start(self: multiprocessing.process.BaseProcess) -> None:
    _note(f"multiprocessing {self.name}")
    _process_start(self)


def pytest_configure(config: pytest.Config) -> None:
    subprocess.Popen._execute_child = _watched_execute_child  # type: ignore[attr-defined]
    multiprocessing.process.BaseProcess.start = _watched_start  # type: ignore[method-assign]


def pytest_unconfigure(config: pytest.Config) -> None:
    subprocess.Popen._execute_child = _popen_execute_child  # type: ignore[attr-defined]
    multiprocessing.process.BaseProcess.start = _process_start  # type: ignore[method-assign]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    _running.append(item)
    try:
        yield
    finally:
        _running.pop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    if call.when != "teardown" or item.get_closest_marker("e2e") is not None:
        return
    what = _started.pop(item.nodeid, None)
    report = outcome.get_result()
    if what is not None and report.passed:
        report.outcome = "failed"
        report.longrepr = (
            f"{item.nodeid} started a process ({what}) but is not marked e2e: "
            "mark it @pytest.mark.e2e (and @pytest.mark.slow if it takes over 10 s)"
        )
