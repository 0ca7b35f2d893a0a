"""``autopilot identify`` flown over MAVLink against a lockstep SITL: the one start-and-wait
the identification tests share."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from auv_lab.campaign.config import dump_yaml
from auv_lab.processes import (
    children,
    console_script,
    free_udp_port,
    sitl_argv,
    start,
    udpout,
    wait_for,
)


def fly_identify(
    tmp: Path,
    scenario: dict[str, Any],
    args: list[str],
    *,
    seed: int,
    vehicle: Path | None = None,
    truth: Path | None = None,
    timeout_s: float = 600.0,
) -> tuple[int, str]:
    """Write ``scenario`` to TMP/scenario.yaml, start the SITL on it in lockstep (the
    ``vehicle`` config, the scenario ``seed``, a ground-truth record to ``truth`` when
    given) and ``autopilot identify --connect ... --clock vehicle ARGS`` against it; wait
    for identify to exit (failing after ``timeout_s``). Returns its exit code and log."""
    dump_yaml(scenario, tmp / "scenario.yaml")
    port = free_udp_port()
    logs = tmp / "logs"
    with children(logs) as started:
        sitl = sitl_argv(
            port, tmp / "scenario.yaml", lockstep=True, config=vehicle, seed=seed, truth=truth
        )
        start(started, "sitl", sitl, logs)
        argv = [*console_script("autopilot"), "identify", "--connect", udpout(port)]
        ident = start(started, "identify", [*argv, "--clock", "vehicle", *args], logs)
        wait_for(lambda: ident.poll() is not None, timeout_s, interval_s=0.2)
        code = ident.poll()
        log = ident.log_path.read_text(encoding="utf-8", errors="replace")
        assert code is not None, f"identify did not finish within {timeout_s:g} s:\n{log[-3000:]}"
    return code, log
