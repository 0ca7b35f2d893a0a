"""``auv-experiment``: run a scenario end to end over real MAVLink and write the report.

For each controller it starts ``auv-sitl`` and ``autopilot`` as separate processes talking
MAVLink over loopback UDP (lockstep by default: deterministic and faster than real time),
waits for the scenario to end, stops both cleanly, then computes the metrics of design §7
from the flight record (:mod:`auv_lab.metrics`) and draws the paper's figures.

Output directory layout::

    DIR/<controller>/flight.jsonl   the service's per-tick flight record
    DIR/<controller>/truth.jsonl    the SITL's ground truth per physics step
    DIR/<controller>/*.log          both processes' logs
    DIR/metrics.json                metrics per controller
    DIR/*.png, DIR/report.md        the report
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from autopilot.config import ServiceConfig
from autopilot.config import load as load_service_config
from autopilot.control.model import ContinuousParams, paper_from_continuous
from auv_common.record import iter_rows, read_columns
from auv_common.settings import ConfigError
from auv_common.shipped import resolve, shipped
from auv_lab import ardusub, estimate_report, estimation, judge, report
from auv_lab.processes import (
    children,
    free_udp_port,
    service_argv,
    sitl_argv,
    start,
    udpout,
)
from auv_lab.spec import Spec
from sitl.scenario import Scenario, disturbance_times_s, load_scenario
from sitl.vehicle_config import PlantConfig, load_vehicle

CONTROLLERS = ("asmc", "smc", "pid")
DEFAULT_SERVICE_CONFIG = shipped("autopilot.yaml")
DEFAULT_VEHICLE_CONFIG = shipped("vehicles/remus100.yaml")


class ExperimentError(RuntimeError):
    """A run did not complete; the message says which process and why."""


@dataclass(frozen=True)
class RunPaths:
    controller: str
    directory: Path
    flight: Path
    truth: Path


def _service_config_for(controller: str, base: Path, out: Path) -> Path:
    """A copy of the service config with the controller chosen, written beside the run."""
    data = yaml.safe_load(base.read_text(encoding="utf-8")) or {}
    data.setdefault("control", {})["controller"] = controller
    out.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return out


def _last_time_s(path: Path) -> float:
    """Tick time of the last complete line of a flight record (0 when there is none yet)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().splitlines()
    except OSError:
        return 0.0
    for line in reversed(lines):
        try:
            return float(json.loads(line)["t_s"])
        except (ValueError, KeyError, TypeError):
            continue
    return 0.0


class Progress:
    """A progress bar on a terminal; a line per quarter of the run otherwise (logs, CI)."""

    def __init__(self, controller: str, total_s: float) -> None:
        self.controller = controller
        self.total_s = total_s
        self.tty = sys.stdout.isatty()
        self._quarter = -1

    def show(self, done_s: float) -> None:
        frac = max(0.0, min(1.0, done_s / self.total_s)) if self.total_s > 0 else 1.0
        text = (
            f"  {self.controller:<5} [{'#' * int(frac * 30):<30}] {done_s:5.1f}/{self.total_s:g} s"
        )
        if self.tty:
            print("\r" + text, end="", flush=True)
        elif int(frac * 4) > self._quarter:
            self._quarter = int(frac * 4)
            print(text, flush=True)

    def finish(self) -> None:
        self.show(self.total_s)
        if self.tty:
            print()


def run_one(
    controller: str,
    scenario_path: Path,
    scenario: Scenario,
    out_dir: Path,
    *,
    service_config: Path,
    vehicle_config: Path,
    realtime: bool,
    seed: int,
    progress: bool = True,
) -> RunPaths:
    """Run ``scenario`` with ``controller`` through the real processes; raise if either fails.

    ``progress=False`` prints nothing (a campaign worker runs many of these).
    """
    run_dir = out_dir / controller
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = RunPaths(controller, run_dir, run_dir / "flight.jsonl", run_dir / "truth.jsonl")
    for p in (paths.flight, paths.truth):
        p.unlink(missing_ok=True)
    port = free_udp_port()
    cfg = _service_config_for(controller, service_config, run_dir / "autopilot.yaml")
    sitl_cmd = sitl_argv(
        port, scenario_path, lockstep=not realtime, config=vehicle_config, seed=seed,
        truth=paths.truth,
    )  # fmt: skip
    service_cmd = service_argv(
        cfg, udpout(port), clock="wall" if realtime else "vehicle", record_path=paths.flight
    )
    total_s = scenario.duration_s
    # Lockstep runs far faster than real time; allow generously for a loaded machine.
    timeout_s = (total_s * 1.5 + 30.0) if realtime else (total_s + 120.0)
    with children(run_dir) as started:
        sitl = start(started, "sitl", sitl_cmd, run_dir)
        service = start(started, "autopilot", service_cmd, run_dir)
        deadline = time.monotonic() + timeout_s
        bar = Progress(controller, total_s) if progress else None
        while sitl.poll() is None:
            if service.poll() is not None:
                raise ExperimentError(
                    f"{controller}: autopilot exited early with code {service.poll()}; "
                    f"see {service.log_path}"
                )
            if time.monotonic() > deadline:
                raise ExperimentError(
                    f"{controller}: scenario did not finish within {timeout_s:.0f} s; "
                    f"see {sitl.log_path}"
                )
            if bar is not None:
                bar.show(_last_time_s(paths.flight))
            time.sleep(0.2 if bar is not None else 0.05)
        if bar is not None:
            bar.finish()
        if sitl.poll() != 0:
            raise ExperimentError(
                f"{controller}: auv-sitl exited with code {sitl.poll()}; see {sitl.log_path}"
            )
        code = service.stop()
        if code != 0:
            raise ExperimentError(
                f"{controller}: autopilot exited with code {code} on SIGTERM; "
                f"see {service.log_path}"
            )
    return paths


def _on_ticks(truth: dict[str, np.ndarray], key: str, t_s: np.ndarray) -> np.ndarray:
    """Ground-truth column ``key`` sampled at the tick times (last physics step at or before)."""
    idx = np.searchsorted(truth["t_s"], t_s, side="right") - 1
    return truth[key][np.clip(idx, 0, len(truth["t_s"]) - 1)]


def vehicle_clock_offset_s(rec: dict[str, np.ndarray]) -> float:
    """How far the record's tick clock runs ahead of the vehicle's (s; 0 without one).

    The median of ``t_s - vehicle_time_s`` over the ticks that have both: 0 in ``vehicle``
    clock mode, the two processes' start-time difference (plus the telemetry's age) in
    ``wall`` mode, where the service's clock starts when it does and the SITL's when it does.
    """
    vt = rec.get("vehicle_time_s")
    if vt is None:
        return 0.0
    d = rec["t_s"] - vt
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else 0.0


def on_vehicle_clock(rec: dict[str, np.ndarray]) -> np.ndarray:
    """Each tick's time on the vehicle's clock (s).

    The tick clock shifted by :func:`vehicle_clock_offset_s`, but never earlier than the
    newest vehicle time the tick had heard (``vehicle_time_s``): the two wall clocks jitter
    against each other by a few tens of milliseconds, and a tick that already holds data
    from after an event must not be placed before it (a real-time paper run put the 25 s
    displacement's first tick at 24.97 s with the shift alone). Non-decreasing; equal to
    ``t_s`` in lockstep.
    """
    shifted = rec["t_s"] - vehicle_clock_offset_s(rec)
    heard = rec.get("vehicle_time_s")
    return shifted if heard is None else np.fmax(shifted, heard)


def load_run(paths: RunPaths, event_times_s: tuple[float, ...] = ()) -> report.RunData:
    """Flight record plus ground truth on the tick times, ready for metrics and plots.

    The record is put on the vehicle's clock (:func:`on_vehicle_clock`), the one the
    scenario's events and the SITL's truth are timed on; ``service_t_s`` keeps the tick
    clock. ``failsafe`` is 1 on the ticks in failsafe (from the text column ``mode``).
    ``event_times_s`` (the scenario's disturbance events) are marked on the plots.

    The "true" [a1, a2, b] are discretized at the tick period the record shows.
    """
    rec = read_columns(paths.flight)
    rec["service_t_s"] = rec["t_s"]
    rec["t_s"] = on_vehicle_clock(rec)
    modes = [r.get("mode") for r in iter_rows(paths.flight)]
    rec["failsafe"] = np.array([m == "failsafe" for m in modes], dtype=float)
    truth = read_columns(paths.truth)
    t = rec["t_s"]
    tick_period_s = float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
    true_model = ContinuousParams(
        alpha_q=_on_ticks(truth, "alpha_q", t),  # type: ignore[arg-type]  # vectorized
        alpha_th=_on_ticks(truth, "alpha_th", t),  # type: ignore[arg-type]
        beta=_on_ticks(truth, "beta", t),  # type: ignore[arg-type]
    )
    true_params = np.column_stack(paper_from_continuous(true_model, tick_period_s))
    return report.RunData(
        controller=paths.controller,
        record=rec,
        truth_depth_m=_on_ticks(truth, "depth_m", t),
        true_params=true_params,
        event_times_s=event_times_s,
    )


def load_fit_report(path: Path) -> dict:
    """An ``autopilot identify`` fit report (JSON), checked to hold the paper structure's
    coefficients; ``ValueError`` names what is wrong."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"cannot read it: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError("not an identify fit report (a JSON object)")
    estimation.identified_band(data, 1.0, 0.05)  # raises naming the missing part
    return data


def theta_max_rad(service: ServiceConfig) -> float:
    """The governor's pitch limit (rad): the step spec's bound and the pitch plot's limit."""
    return service.control.governor.theta_max_rad


def judgement_for(scenario: Scenario, plant: PlantConfig, service: ServiceConfig) -> judge.Plan:
    """What the runs of ``scenario`` are judged by (its ``judge:``; :mod:`auv_lab.judge`)."""
    times = judge.ServiceTimes(
        stale_s=service.failsafe.stale_s,
        resume_ticks=service.failsafe.resume_ticks,
        tick_period_s=service.period_s,
    )
    return judge.plan(scenario, plant, theta_max_rad(service), Spec(), times=times)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="auv-experiment", description=__doc__.split("\n")[0])
    parser.add_argument(
        "scenario", type=Path, help="scenario YAML, or a shipped scenario's name (e.g. paper)"
    )
    parser.add_argument("--controller", choices=(*CONTROLLERS, "all"), default="asmc")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--realtime", action="store_true", help="wall clocks instead of lockstep")
    parser.add_argument("--config", type=Path, default=DEFAULT_SERVICE_CONFIG)
    parser.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE_CONFIG)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--identified", type=Path, default=None,
        help="an `autopilot identify` fit report (OUT.json): Fig. 5 judges the online "
        "estimate against its 95 %% band too",
    )  # fmt: skip
    ardusub.add_arguments(parser)
    args = parser.parse_args(argv)
    firmware = ardusub.from_arguments(parser, args)

    try:
        args.scenario = resolve(args.scenario, "scenarios")  # a path or a shipped name
        args.vehicle = resolve(args.vehicle, "vehicles")
        scenario = load_scenario(args.scenario)
        plant = load_vehicle(args.vehicle).plant
        service = load_service_config(args.config)
    except ConfigError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        fit_report = None if args.identified is None else load_fit_report(args.identified)
    except ValueError as exc:
        print(f"error: --identified {args.identified}: {exc}", file=sys.stderr)
        return 2
    try:
        judgement = judgement_for(scenario, plant, service)
    except ValueError as exc:
        print(f"error: {args.scenario}: judge: {exc}", file=sys.stderr)
        return 2
    events = disturbance_times_s(scenario)
    out_dir = args.out or Path("runs") / args.scenario.stem
    out_dir.mkdir(parents=True, exist_ok=True)
    controllers = CONTROLLERS if args.controller == "all" else (args.controller,)
    mode = "real time" if args.realtime else "lockstep"
    if firmware is not None:
        mode = f"ArduSub firmware, --speedup {firmware.speedup:g}"
    print(f"scenario {args.scenario} ({scenario.duration_s:g} s, {mode}) -> {out_dir}")
    runs: list[report.RunData] = []
    verdicts: dict[str, judge.Verdict] = {}
    fly = run_one if firmware is None else firmware.run_one
    for name in controllers:
        try:
            paths = fly(
                name, args.scenario, scenario, out_dir,
                service_config=args.config, vehicle_config=args.vehicle,
                realtime=args.realtime, seed=args.seed,
            )  # fmt: skip
        except (ExperimentError, ardusub.FirmwareError) as exc:
            print(f"\nerror: {exc}", file=sys.stderr)
            return 1
        try:
            run = load_run(paths, events)
        except (OSError, ValueError) as exc:
            print(f"\nerror: {name}: cannot read the run's records: {exc}", file=sys.stderr)
            return 1
        runs.append(run)
        verdicts[name] = judge.evaluate(judgement, run.record)
    saved = {n: judge.as_json(judgement, v) for n, v in verdicts.items()}
    (out_dir / "metrics.json").write_text(json.dumps(saved, indent=2) + "\n", encoding="utf-8")
    table = report.metrics_table(judgement, verdicts)
    print()
    print(f"judged: {judgement.kind}: {judgement.words}")
    print(table)
    title = scenario.name or args.scenario.stem
    plots = report.write_plots(
        runs, out_dir, title, judgement, theta_max_rad(service),
        service.control.law.elevator_limit_rad, fit_report,
    )  # fmt: skip
    notes = [
        f"**Scenario** `{args.scenario}` ({mode}, seed {args.seed}): "
        + report.describe_scenario(scenario),
        f"**Judged** (`judge: {scenario.judge}`"
        + (f", here {judgement.kind}" if scenario.judge != judgement.kind else "")
        + f"; docs/campaigns.md): {judgement.words}. Times are on the vehicle's clock.",
    ]
    if firmware is not None:
        notes.insert(0, firmware.describe())
    estimating = [r for r in runs if report.estimates(r)]
    if estimating:
        notes.append(report.estimation_text(estimating))
        memory = service.control.identifier.memory_s
        notes.append(estimate_report.band_text(estimating, memory, fit_report))
    page = report.write_markdown(
        out_dir, f"Scenario {title}: {', '.join(controllers)}", table, plots, notes
    )
    print(f"\nreport: {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
