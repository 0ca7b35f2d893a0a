"""The e2e mark is enforced (tests/conftest.py): a test that starts a process without it
fails at tear-down naming itself; with the mark, or without a process, it passes."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"


@pytest.mark.e2e  # the inner tests' processes are started while this test runs
def test_a_test_starting_a_process_without_the_e2e_mark_fails_naming_itself(
    pytester: pytest.Pytester,
) -> None:
    pytester.makeconftest(CONFTEST.read_text(encoding="utf-8"))
    pytester.makepyfile(
        test_inner="""
import multiprocessing
import subprocess
import sys

import pytest


def test_unmarked_subprocess():
    subprocess.run([sys.executable, "-c", "pass"], check=True, timeout=60)


def test_unmarked_multiprocessing():
    p = multiprocessing.get_context("spawn").Process(target=print)
    p.start()
    p.join(60)


@pytest.mark.e2e
def test_marked_subprocess():
    subprocess.run([sys.executable, "-c", "pass"], check=True, timeout=60)


def test_no_process():
    assert sum([1, 2]) == 3
"""
    )
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-p", "no:xdist")
    result.assert_outcomes(passed=4, errors=2)
    result.stdout.fnmatch_lines(
        [
            "*test_unmarked_subprocess started a process (subprocess *) but is not marked e2e*",
            "*test_unmarked_multiprocessing started a process (multiprocessing *) but is not*",
        ]
    )
