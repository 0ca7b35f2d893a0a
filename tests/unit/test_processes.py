"""Children started for tests and runs are always stopped, and their output stays readable."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from auv_lab.processes import children, free_udp_port, start, wait_for


@pytest.mark.e2e
def test_children_are_stopped_on_the_way_out_and_output_survives(tmp_path: Path) -> None:
    with children(tmp_path) as started:
        child = start(
            started, "sleeper", [sys.executable, "-c", "print('up', flush=True); "
                                 "import time; time.sleep(60)"], tmp_path
        )  # fmt: skip
        assert wait_for(lambda: "up" in child.output(), timeout_s=10.0)
        assert child.poll() is None
    assert child.poll() is not None  # SIGTERM reached it
    assert "up" in child.output()  # readable after stop


def test_free_udp_port_is_bindable_on_loopback() -> None:
    import socket

    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        assert s.getsockname()[1] == port


def test_the_command_lines_parse_with_the_programs_own_parsers() -> None:
    from autopilot.cli import build_parser as service_parser
    from auv_lab.processes import service_argv, sitl_argv, udpout
    from sitl.cli import build_parser as sitl_parser

    sitl = sitl_argv(
        14560, "hold.yaml", "--duration", "5", lockstep=True, config="remus.yaml", seed=3,
        truth="truth.jsonl", log_level="WARNING",
    )  # fmt: skip
    got = sitl_parser().parse_args(sitl[sitl.index("--listen") :])
    assert (got.listen, got.scenario, got.config) == (
        "udpin:127.0.0.1:14560",
        "hold.yaml",
        "remus.yaml",
    )
    assert (got.lockstep, got.seed, got.record, got.duration) == (True, 3, "truth.jsonl", 5.0)
    assert got.log_level == "WARNING"
    assert not sitl_parser().parse_args(sitl_argv(1)[-2:]).lockstep  # real time by default

    svc = service_argv("a.yaml", udpout(14560), clock="wall", record_path="f.jsonl")
    got = service_parser().parse_args(svc[svc.index("run") :])
    assert (got.config, got.connect, got.clock, got.record) == (
        "a.yaml", "udpout:127.0.0.1:14560", "wall", "f.jsonl",
    )  # fmt: skip
    assert service_parser().parse_args(service_argv("a.yaml", "x")[-7:]).clock == "vehicle"
