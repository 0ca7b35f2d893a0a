"""auv-campaign: campaign files, reproducible draws, Dask execution (a LocalCluster and a real
``dask scheduler`` + ``dask worker`` processes), resume, error rows, MAVLink cases.

Campaigns here are a few cases of one or two controllers, so the whole file takes
seconds of closed-loop time; the processes are started on loopback and stopped by pid.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from auv_lab.campaign import cli
from auv_lab.campaign.case import draw, run_case, setup
from auv_lab.campaign.config import load_campaign
from auv_lab.campaign.results import wilson
from auv_lab.processes import children, start, wait_for
from auv_lab.spec import heave_coupling_ratio

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"


def campaign_file(tmp_path: Path, body: str, name: str = "c.yaml") -> Path:
    """A campaign file in ``tmp_path`` pointing at the shipped scenario/vehicle/service."""
    path = tmp_path / name
    path.write_text(
        f"scenario: {CONFIG / 'scenarios' / 'paper.yaml'}\n"
        f"vehicle: {CONFIG / 'vehicles' / 'remus100.yaml'}\n"
        f"service_config: {CONFIG / 'autopilot.yaml'}\n" + body,
        encoding="utf-8",
    )
    return path


MONTE_CARLO = """
name: small
controllers: [asmc, pid]
cases: 6
seed: 3
vary:
  coefficient_factor: {uniform: [0.7, 1.3]}
  net_buoyancy_n: {uniform: [-3.0, 3.0]}
  speed_mps: {uniform: [1.2, 2.0]}
"""


def rows_of(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_the_shipped_campaign_files_load() -> None:
    mc = load_campaign(CONFIG / "campaigns" / "monte-carlo.yaml")
    assert (mc.cases, mc.seed, mc.controllers) == (50, 7, ("asmc", "smc", "pid"))
    assert len([n for n in mc.drawn_names if n.startswith("factor.")]) == 13
    sweep = load_campaign(CONFIG / "campaigns" / "gain-sweep.yaml")
    assert sweep.grid_size == 16 and sweep.cases == 32
    points = {
        (v["control.law.boundary_layer_radps"], v["control.governor.depth_time_constant_s"])
        for v in (draw(sweep, i) for i in range(16))
    }
    assert len(points) == 16  # the grid is covered once per 16 cases
    assert (
        draw(sweep, 3)["control.law.boundary_layer_radps"]
        == draw(sweep, 19)["control.law.boundary_layer_radps"]
    )
    assert draw(sweep, 3)["noise_seed"] != draw(sweep, 19)["noise_seed"]  # a replicate


def test_same_seed_same_draws_whatever_the_order_and_another_seed_differs(
    tmp_path: Path,
) -> None:
    a = load_campaign(campaign_file(tmp_path, MONTE_CARLO))
    b = load_campaign(campaign_file(tmp_path, MONTE_CARLO, "again.yaml"))
    forward = [draw(a, i) for i in range(6)]
    backward = [draw(b, i) for i in reversed(range(6))][::-1]
    assert forward == backward
    other = [draw(a, i, seed=4) for i in range(6)]
    assert all(x["speed_mps"] != y["speed_mps"] for x, y in zip(forward, other, strict=True))
    for v in forward:
        assert 1.2 <= v["speed_mps"] <= 2.0 and -3.0 <= v["net_buoyancy_n"] <= 3.0
        assert all(0.7 <= v[k] <= 1.3 for k in v if k.startswith("factor."))
    # the draw reaches the plant and the scenario, and the spec follows the plant's speed
    case = setup(a, 0, forward[0])
    assert case.scenario.initial.speed_mps == forward[0]["speed_mps"]
    buoy = [e for e in case.scenario.events if e.kind == "buoyancy"]
    assert [e.params["net_buoyancy_n"] for e in buoy] == [forward[0]["net_buoyancy_n"]]
    assert case.plant.m_uw_kg == pytest.approx(24.0 * forward[0]["factor.m_uw_kg"])
    assert case.plant_spec.settling_bound_s == pytest.approx(
        10.0 / (forward[0]["speed_mps"] * 0.5 + 0.1)
    )


def test_wilson_interval_is_inside_0_1_and_matches_a_known_value() -> None:
    lo, hi = wilson(27, 50)
    assert lo == pytest.approx(0.4039, abs=1e-3) and hi == pytest.approx(0.6703, abs=1e-3)
    assert wilson(0, 50)[0] == 0.0 and 0.06 < wilson(0, 50)[1] < 0.08
    assert wilson(50, 50)[1] == 1.0
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_bad_campaign_keys_are_reported_all_at_once_with_file_key_and_bound(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        "scenario: nowhere.yaml\n"
        "controllers: [asmc, lqr]\n"
        "cases: 0\n"
        "colour: blue\n"
        "control: {law.no_such_gain: 1.0}\n"
        "spec: {overshoot_max_m: -1}\n"
        "vary:\n"
        "  speed_mps: {uniform: [0.5, 9.0]}\n"
        "  wind_mps: {uniform: [0, 1]}\n"
        "  net_buoyancy_n: {triangular: [1, 2]}\n"
        "  control.governor.theta_max_deg: {choice: [20, 90]}\n",
        encoding="utf-8",
    )
    code = cli.main([str(path)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    expected = {
        "controllers[1]": "'lqr' is not one of",
        "cases": "below the minimum 1",
        "colour": "unknown key",
        "control.law.no_such_gain": "unknown control key",
        "spec.overshoot_max_m": "below the minimum 0",
        "vary.speed_mps.uniform[1]": "above the maximum 5",
        "vary.wind_mps": "unknown quantity",
        "vary.net_buoyancy_n": "expected a value or one of",
        "vary.control.governor.theta_max_deg.choice[1]": "above the maximum 60",
        "scenario": "nowhere.yaml: cannot read",
    }
    for key, message in expected.items():
        hits = [ln for ln in lines if f"{path}: {key}: " in ln and message in ln]
        assert hits, f"{key!r} / {message!r} not in:\n{err}"
    assert len(lines) == len(expected), err


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_local_cluster_of_two_workers_runs_every_case_and_writes_the_outputs(
    tmp_path: Path,
) -> None:
    out = tmp_path / "out"
    path = campaign_file(tmp_path, MONTE_CARLO)
    assert cli.main([str(path), "--out", str(out), "--workers", "2", "--cases", "8"]) == 0
    rows = rows_of(out)
    assert sorted((int(r["case"]), r["controller"]) for r in rows) == [
        (i, c) for i in range(8) for c in ("asmc", "pid")
    ]
    workers = {r["worker"] for r in rows}
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    assert all(r["error"] == "" for r in rows)
    for r in rows:  # each row's verdict is its criteria
        crit = [r[k] == "true" for k in r if k.startswith("pass_")]
        assert len(crit) == 5 and (r["passed"] == "true") == all(crit)
    summary = json.loads((out / "summary.json").read_text())
    for name in ("asmc", "pid"):
        s = summary["controllers"][name]
        mine = [r for r in rows if r["controller"] == name]
        assert s["cases"] == 8 and s["passed"] == sum(r["passed"] == "true" for r in mine)
        lo, hi = s["wilson95"]
        assert lo <= s["share"] <= hi
    for name in ("asmc", "pid"):  # the heave-coupled plants are counted from the rows
        s = summary["controllers"][name]
        coupled = [
            r for r in rows if r["controller"] == name and float(r["heave_coupling_ratio"]) >= 1
        ]
        assert s["coupled"] == len(coupled)
        assert s["passed_coupled"] == sum(r["passed"] == "true" for r in coupled)
    report = (out / "report.md").read_text()
    for png in ("share.png", "failed_criteria.png", "speed_buoyancy.png", "metrics.png"):
        assert f"]({png})" in report and (out / png).stat().st_size > 5000
    # the rows are the draws: re-running case 5 alone gives the same figures
    again = run_case(load_campaign(path), 5)
    first = next(r for r in rows if r["case"] == "5" and r["controller"] == "asmc")
    assert float(first["settling_time_s"]) == again[0]["settling_time_s"]
    assert float(first["speed_mps"]) == again[0]["speed_mps"]
    # the coupling ratio is the drawn plant's at its drawn speed
    campaign = load_campaign(path)
    plant = setup(campaign, 5, draw(campaign, 5)).plant
    ratio = heave_coupling_ratio(plant, float(first["speed_mps"]))
    assert float(first["heave_coupling_ratio"]) == pytest.approx(ratio, rel=1e-12)
    assert 0.3 < ratio < 1.2


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_resume_runs_only_the_missing_cases_and_keeps_the_others(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    path = campaign_file(tmp_path, MONTE_CARLO)
    assert cli.main([str(path), "--out", str(out), "--workers", "1", "--cases", "3"]) == 0
    before = rows_of(out)
    assert cli.main([str(path), "--out", str(out), "--workers", "1", "--cases", "5"]) == 1
    assert "--resume" in capsys.readouterr().err  # nothing is overwritten by accident
    assert rows_of(out) == before
    capsys.readouterr()
    args = [str(path), "--out", str(out), "--workers", "1", "--cases", "5", "--resume"]
    assert cli.main(args) == 0
    assert "ran 2 cases (3 already done)" in capsys.readouterr().out
    after = rows_of(out)
    assert after[: len(before)] == before  # same rows, same wall times: not rerun
    assert sorted({int(r["case"]) for r in after}) == [0, 1, 2, 3, 4]
    assert len(after) == 10
    # a different seed, or a changed distribution, cannot resume into the same directory
    assert cli.main([*args, "--seed", "99"]) == 1
    assert "seed" in capsys.readouterr().err
    path.write_text(path.read_text().replace("[1.2, 2.0]", "[1.2, 1.9]"))
    assert cli.main(args) == 1
    assert "definition_sha256" in capsys.readouterr().err
    assert rows_of(out) == after


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_case_that_raises_is_a_row_with_its_error_and_the_others_still_run(
    tmp_path: Path,
) -> None:
    # case 1 is a plant too slow to dive against a 0.2 m/s upward current: no bound, no run
    body = (
        "controllers: [asmc]\nseed: 1\n"
        "vary:\n  speed_mps: {grid: [1.5, 0.2, 1.6]}\n  current_vertical_mps: -0.2\n"
    )
    out = tmp_path / "out"
    assert cli.main([str(campaign_file(tmp_path, body)), "--out", str(out), "--workers", "2"]) == 0
    rows = {int(r["case"]): r for r in rows_of(out)}
    assert sorted(rows) == [0, 1, 2]
    assert rows[1]["passed"] == "false"
    assert rows[1]["error"].startswith("ValueError: u sin(theta_max) + w_c = -0.100 m/s")
    assert rows[0]["error"] == rows[2]["error"] == ""
    assert math.isfinite(float(rows[0]["settling_time_s"]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controllers"]["asmc"]["errors"] == 1
    assert "1 runs ended in an error" in (out / "report.md").read_text()


def dask_cli(name: str) -> list[str]:
    """argv prefix of this environment's ``dask`` command."""
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "distributed.cli.dask_" + name]


@contextlib.contextmanager
def dask_cluster(tmp_path: Path, env: dict[str, str] | None = None) -> Iterator[tuple[str, list]]:
    """A real ``dask scheduler`` and two ``dask worker`` processes on loopback (port chosen
    by the scheduler, read from its scheduler file), stopped by pid on the way out."""
    scheduler_file = tmp_path / "scheduler.json"
    logs = tmp_path / "logs"
    with children(logs) as started:
        start(started, "scheduler", [
            *dask_cli("scheduler"), "scheduler", "--host", "127.0.0.1", "--port", "0",
            "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
            "--scheduler-file", str(scheduler_file),
        ], logs, env)  # fmt: skip
        assert wait_for(scheduler_file.exists, 60.0), (logs / "scheduler.log").read_text()
        time.sleep(0.2)  # the file is written whole, but give the writer its close
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker_argv = [
            *dask_cli("worker"), "worker", address, "--host", "127.0.0.1",
            "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
        ]  # fmt: skip
        workers = [start(started, f"worker{k}", worker_argv, logs, env) for k in (1, 2)]
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address, workers
        pids = [c.pid for c in started]
    for pid in pids:  # all stopped (reaped) by pid
        status = Path(f"/proc/{pid}/status")
        assert not status.exists() or "zombie" in status.read_text().lower()


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_a_real_dask_scheduler_and_two_dask_workers_run_the_campaign(tmp_path: Path) -> None:
    from distributed import Client

    with dask_cluster(tmp_path) as (address, _):
        with Client(address, timeout="30s") as client:
            expected = set(client.scheduler_info()["workers"])
        out = tmp_path / "out"
        path = campaign_file(tmp_path, MONTE_CARLO)
        args = [str(path), "--out", str(out), "--scheduler", address, "--cases", "8"]
        assert cli.main(args) == 0
        rows = rows_of(out)
        assert len(rows) == 16 and all(r["error"] == "" for r in rows)
        assert {r["worker"] for r in rows} == expected  # results from both workers


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_a_worker_killed_mid_campaign_leaves_rows_with_its_error_and_a_whole_campaign(
    tmp_path: Path,
) -> None:
    """SIGKILL one of two real workers while it runs cases. With Dask's retries off
    (allowed-failures 0) the cases it held end as KilledWorker rows; the other worker
    finishes every other case: nothing is lost and the campaign completes."""
    env = {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    with dask_cluster(tmp_path, env) as (address, workers):
        out = tmp_path / "out"
        path = campaign_file(tmp_path, MONTE_CARLO)
        args = [str(path), "--out", str(out), "--scheduler", address, "--cases", "40"]
        result: list[int] = []
        runner = threading.Thread(target=lambda: result.append(cli.main(args)))
        runner.start()
        assert wait_for(lambda: (out / "results.csv").exists() and len(rows_of(out)) >= 4, 120.0)
        workers[0].signal(signal.SIGKILL)
        runner.join(180)
        assert result == [0]
    rows = rows_of(out)
    assert sorted({int(r["case"]) for r in rows}) == list(range(40))
    assert len(rows) == 80
    killed = [r for r in rows if r["error"]]
    assert killed and all("KilledWorker" in r["error"] for r in killed)
    assert all(r["passed"] == "false" for r in killed)
    assert len(killed) < len(rows)


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_mavlink_mode_runs_cases_through_the_real_processes_in_the_workers_and_agrees(
    tmp_path: Path,
) -> None:
    body = "controllers: [asmc]\ncases: 2\nseed: 5\nvary:\n  speed_mps: {grid: [1.3, 1.7]}\n"
    path = campaign_file(tmp_path, body)
    out = tmp_path / "out"
    args = [str(path), "--out", str(out), "--mode", "mavlink", "--workers", "2"]
    assert cli.main(args) == 0
    campaign = load_campaign(path)
    for mav in rows_of(out):
        assert mav["error"] == "", mav["error"]
        assert mav["worker"].startswith("tcp://127.0.0.1:")
        [inp] = run_case(campaign, int(mav["case"]), mode="inprocess")
        assert (mav["passed"] == "true") == inp["passed"]
        assert float(mav["settling_time_s"]) == pytest.approx(inp["settling_time_s"], abs=0.2)
        assert float(mav["recovery_time_s"]) == pytest.approx(inp["recovery_time_s"], abs=0.3)
        assert float(mav["steady_rms_final_m"]) == pytest.approx(
            inp["steady_rms_final_m"], abs=0.01
        )
        assert float(mav["wall_s"]) > 5 * inp["wall_s"]  # it really ran the processes


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_running_cases_loads_no_plotting_module(tmp_path: Path) -> None:
    """matplotlib is the report's only: a worker running in-process cases never imports it."""
    import subprocess

    path = campaign_file(tmp_path, MONTE_CARLO)
    code = (
        "import sys\n"
        "from auv_lab.campaign import cli, run\n"
        "from auv_lab.campaign.case import run_case\n"
        "from auv_lab.campaign.config import load_campaign\n"
        f"rows = run_case(load_campaign({str(path)!r}), 0)\n"
        "assert all(r['error'] == '' for r in rows), rows\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=50
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_each_distribution_draws_within_its_declaration_and_reaches_the_case(
    tmp_path: Path,
) -> None:
    body = """
controllers: [asmc]
cases: 200
vary:
  fin_limit_deg: {choice: [15, 20, 25]}
  noise_seed: {uniform: [10, 12]}
  net_buoyancy_n: {normal: [0.0, 200.0]}        # wide: clipped to the declared +-100 N
  current_vertical_mps: {uniform: [0.0, 0.2]}
  control.law.boundary_layer_radps: 0.2
  factor.m_uw_kg: 1.5
"""
    campaign = load_campaign(campaign_file(tmp_path, body))
    draws = [draw(campaign, i) for i in range(200)]
    fins = {round(math.degrees(d["fin_limit_rad"]), 6) for d in draws}
    assert fins == {15.0, 20.0, 25.0}
    assert {d["noise_seed"] for d in draws} == {10, 11, 12}
    assert all(isinstance(d["noise_seed"], int) for d in draws)
    buoy = [d["net_buoyancy_n"] for d in draws]
    assert min(buoy) == -100.0 and max(buoy) == 100.0  # clipped, and some are
    assert all(-100.0 <= b <= 100.0 for b in buoy)
    case = setup(campaign, 0, draws[0])
    assert case.plant.fin_limit_rad == draws[0]["fin_limit_rad"]
    assert case.plant.m_uw_kg == pytest.approx(24.0 * 1.5)
    assert case.control.law.boundary_layer_radps == 0.2
    assert case.noise_seed == draws[0]["noise_seed"]
    [current] = [e for e in case.scenario.events if e.kind == "current"]
    assert current.params == {
        "vertical_mps": draws[0]["current_vertical_mps"],
        "horizontal_mps": 0.0,
    }
    assert case.plant_spec.current_along_step_mps == draws[0]["current_vertical_mps"]


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_campaign_that_cannot_start_leaves_nothing_that_blocks_the_next_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The scheduler cannot be reached (a loopback port nobody listens on: Dask gives up
    after its 20 s connect timeout): exit 1 with the reason, and the output folder is left
    as it was, so the same command runs once the cluster is there, without --resume; so
    does a folder with a results.csv that holds no case yet."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        nobody = s.getsockname()[1]  # closed again: nothing listens there
    out = tmp_path / "out"
    path = campaign_file(tmp_path, MONTE_CARLO)
    args = [str(path), "--out", str(out), "--cases", "1"]
    assert cli.main([*args, "--scheduler", f"tcp://127.0.0.1:{nobody}"]) == 1
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    assert not out.exists()  # no results.csv, no campaign.json, no empty folder
    # a folder that already held something keeps it, and only loses what the start made
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    assert cli.main([*args, "--scheduler", f"tcp://127.0.0.1:{nobody}"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    # a start killed before its first case (kill -9: no clean-up) leaves a header alone
    (out / "results.csv").write_text("case,seed,controller,passed\n")
    capsys.readouterr()
    assert cli.main([*args, "--workers", "1"]) == 0, capsys.readouterr().err
    assert len(rows_of(out)) == 2  # case 0, asmc and pid
