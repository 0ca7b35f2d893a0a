"""Run a scenario through real ArduSub firmware: ``auv-experiment SCENARIO --ardusub PATH``.

Three processes and one ground-station connection, all on loopback, on ports shifted by
the firmware's instance ``-I N`` so that they are free: the firmware (an ArduSub SITL
binary, run as it is in its own scratch folder, ``--model JSON``); ``auv-sitl
--ardupilot-json`` as its physics (the bundled REMUS 100, held at the surface until
SIGUSR1 starts the dive); the service on the firmware's SERIAL1, its only connection; and
:class:`GroundStation` on SERIAL0, which sets the firmware up and sends the scenario's
depth targets as a pilot would. The scenario's clock is the firmware's, counted from the
dive's start; ``flight.jsonl`` holds the dive only (:func:`dive_record`), so the judges
and plots read it as a bundled-SITL run. The readiness checks and the set-up sequence:
docs/sitl-ardusub.md.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import math
import os
import signal
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import load as load_service_config
from auv_common.wire import SET_SERVO_FUNCTIONS
from auv_lab.ardusub_gcs import FirmwareError, GroundStation
from auv_lab.processes import Child, children, console_script, service_argv, start
from sitl.ardupilot_json import DIVE_TEXT
from sitl.scenario import Scenario

ENV_BINARY = "ARDUSUB_SITL"
SEA_WATER_SPEC_GRAV = 1.024  # the firmware simulates sea water (10,041 Pa per metre)
# The waits allow the vehicle this many times real time (whatever --speedup asked): at low
# priority on a busy computer it may run well below real time.
SLOW = 3.0
NICE = ("nice", "-n", "10")  # the vehicle's processes (below the service's priority)
SIM_RATE_HZ = 400  # one physics frame per ArduSub main-loop tick (its default is 1200)
ARDUSUB_MANUAL = 19
EKF_READY = (
    mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_VERT_ABS
)  # what a depth loop needs of the firmware's EKF


def binary_from_env() -> str | None:
    """``$ARDUSUB_SITL`` when it names an executable file, else None."""
    path = os.environ.get(ENV_BINARY, "")
    return path if path and os.path.isfile(path) and os.access(path, os.X_OK) else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ardusub [PATH]`` and ``--speedup S`` of ``auv-experiment``."""
    parser.add_argument(
        "--ardusub",
        nargs="?",
        const="",
        metavar="PATH",
        help=f"fly through this ArduSub SITL binary (no PATH: ${ENV_BINARY}) with the bundled "
        "vehicle as its physics, instead of the bundled SITL alone",
    )
    parser.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="--ardusub: the firmware's --speedup (1: real time, the service on its wall "
        "clock; faster: the service on the firmware's clock)",
    )


def from_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Firmware | None:
    """The :class:`Firmware` the arguments ask for (None: the bundled SITL); a usage error
    names a missing binary or a bad speed-up."""
    if args.ardusub is None:
        if args.speedup != 1.0:
            parser.error("--speedup: only with --ardusub (the bundled SITL runs in lockstep)")
        return None
    path = args.ardusub or os.environ.get(ENV_BINARY, "")
    if not path:
        parser.error(f"--ardusub: no PATH given and ${ENV_BINARY} is not set")
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        parser.error(f"--ardusub: {path} is not an executable file")
    if not (math.isfinite(args.speedup) and 1.0 <= args.speedup <= 20.0):
        parser.error(f"--speedup: {args.speedup:g} is outside 1..20")
    return Firmware(Path(path).resolve(), args.speedup)


def _free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 1, last: int = 60) -> tuple[int, IO[bytes]]:
    """An instance number N whose ports (TCP 5760-5763 + 10 N, UDP 9002 + 10 N and the
    SITL's RC input 5501 + 10 N) are free now, and a lock on N (a file in the temporary
    folder, flock'ed) that keeps other runners on this computer off it until it is closed:
    two runs started together would otherwise find the same ports free."""
    for n in range(first, last + 1):
        lock = open(Path(tempfile.gettempdir()) / f"auv-ardusub-instance-{n}.lock", "wb")  # noqa: SIM115
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        tcp = [5760 + 10 * n + i for i in range(4)]
        udp = [9002 + 10 * n, 5501 + 10 * n]
        if all(_free(socket.SOCK_STREAM, p) for p in tcp) and all(
            _free(socket.SOCK_DGRAM, p) for p in udp
        ):
            return n, lock
        lock.close()
    raise FirmwareError(f"no free ArduPilot SITL instance between {first} and {last}")


def _last_rows(path: Path, n: int = 5) -> list[dict[str, Any]]:
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 16384))
            lines = f.read().splitlines()[-n:]
    except OSError:
        return []
    out = []
    for line in lines:
        with contextlib.suppress(ValueError):
            out.append(json.loads(line))
    return out


def _has_depth(path: Path) -> bool:
    return any(isinstance(r.get("depth_m"), (int, float)) for r in _last_rows(path))


def dive_record(raw: Path, out: Path, dive_vehicle_s: float) -> int:
    """The dive part of the service's record, on the scenario's clock: the rows from the
    first tick with the controller engaged, the vehicle's clock (``vehicle_time_s``, the
    firmware's time since boot) counted from ``dive_vehicle_s`` (the firmware's time at
    the dive's start) and the tick clock (``t_s``) shifted with it (the first engaged
    tick's). Returns the rows written (0: never engaged)."""
    rows = 0
    shift: float | None = None
    with open(raw, encoding="utf-8") as src, open(out, "w", encoding="utf-8") as dst:
        for line in src:
            try:
                row = json.loads(line)
                t = float(row["t_s"])
            except (ValueError, KeyError, TypeError):
                continue
            vt = row.get("vehicle_time_s")
            if shift is None:
                if row.get("controller", "off") == "off" or not isinstance(vt, (int, float)):
                    continue
                shift = t - (vt - dive_vehicle_s)  # the tick clock beside the vehicle's
            row["t_s"] = round(t - shift, 6)
            if isinstance(vt, (int, float)):
                row["vehicle_time_s"] = round(vt - dive_vehicle_s, 6)
            dst.write(json.dumps(row) + "\n")
            rows += 1
    return rows


@dataclass
class Firmware:
    """One ArduSub SITL binary and how to run it; :meth:`run_one` flies one controller."""

    binary: Path
    speedup: float = 1.0
    home: str = "33.810313,-118.393867,0,0"
    versions: list[str] = field(default_factory=list)

    def clock(self) -> str:
        """The service's clock: its wall clock in real time, the firmware's when faster."""
        return "wall" if self.speedup == 1.0 else "vehicle"

    def describe(self) -> str:
        version = self.versions[0] if self.versions else "version not reported"
        return (
            f"**Through ArduSub firmware** `{self.binary}` ({version}; SITL, --speedup "
            f"{self.speedup:g}, physics `auv-sitl --ardupilot-json`, service on its "
            f"{self.clock()} clock connected only to the firmware's SERIAL1)"
        )

    def run_one(
        self,
        controller: str,
        scenario_path: Path,
        scenario: Scenario,
        out_dir: Path,
        *,
        service_config: Path,
        vehicle_config: Path,
        realtime: bool = True,
        seed: int = 1,
        progress: bool = True,
        service_overrides: dict[str, Any] | None = None,
    ) -> Any:
        """Fly ``scenario`` with ``controller`` through the firmware; the same RunPaths as
        :func:`auv_lab.experiment.run_one` (``realtime`` is the firmware's: ignored)."""
        from auv_lab.experiment import RunPaths

        run_dir = out_dir / controller
        (run_dir / "ardusub").mkdir(parents=True, exist_ok=True)
        paths = RunPaths(controller, run_dir, run_dir / "flight.jsonl", run_dir / "truth.jsonl")
        raw = run_dir / "service-flight.jsonl"
        for p in (paths.flight, paths.truth, raw):
            p.unlink(missing_ok=True)
        n, lock = free_instance()
        with lock:
            return self._run_instance(
                n, controller, scenario_path, scenario, paths, raw, service_config,
                vehicle_config, seed, progress, service_overrides,
            )  # fmt: skip

    def _run_instance(
        self, n: int, controller: str, scenario_path: Path, scenario: Scenario, paths: Any,
        raw: Path, service_config: Path, vehicle_config: Path, seed: int, progress: bool,
        service_overrides: dict[str, Any] | None,
    ) -> Any:  # fmt: skip
        """:meth:`run_one` on instance ``n`` (locked by the caller)."""
        from auv_lab.experiment import Progress

        run_dir = paths.directory
        scratch = run_dir / "ardusub"
        cfg = _service_config(
            controller, service_config, run_dir / "autopilot.yaml", service_overrides
        )
        servo = load_service_config(cfg).output.servo  # the stern plane's output (AUX1: 9)
        noise_m = _depth_noise_m(vehicle_config)
        # The firmware's baro noise is uniform in +-RND (m): the vehicle file's standard
        # deviation for both (its default Bar30 noise, 0.2 m, is ten times a Bar30's).
        rnd = noise_m * math.sqrt(3.0)
        (scratch / "auv.parm").write_text(
            f"SIM_RATE_HZ {SIM_RATE_HZ}\nSIM_BARO_RND {rnd:.4f}\nSIM_BAR2_RND {rnd:.4f}\n",
            encoding="utf-8",
        )
        physics_cmd = [
            *console_script("auv-sitl"), "--ardupilot-json", f"127.0.0.1:{9002 + 10 * n}",
            "--config", str(vehicle_config), "--scenario", str(scenario_path),
            "--seed", str(seed), "--record", str(paths.truth), "--hold", "3600",
            "--servo", str(servo),
        ]  # fmt: skip
        fw_cmd = [
            str(self.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{self.speedup:g}",
            "--home", self.home, "--defaults", "auv.parm", "-I", str(n), "-w",
        ]  # fmt: skip
        svc_cmd = service_argv(
            cfg, f"tcp:127.0.0.1:{5762 + 10 * n}", clock=self.clock(), record_path=raw
        )
        with children(run_dir) as started:
            # The vehicle (firmware + physics, in lockstep) yields the CPU to the service: on a
            # busy computer it runs slower, never the service late in vehicle time.
            physics = start(started, "physics", [*NICE, *physics_cmd], run_dir)
            _wait_output(physics, "JSON physics on", 20.0)
            firmware = start(started, "ardusub", [*NICE, *fw_cmd], scratch, cwd=scratch)
            gcs = GroundStation(5760 + 10 * n, 20.0)
            try:
                self._prepare(gcs, firmware, servo)
                service = start(started, "autopilot", svc_cmd, run_dir)
                gcs.wait(
                    "the service's first depth",
                    lambda: _has_depth(raw) and gcs.state.service_seen,
                    SLOW * 20.0,
                )
                _check_alive(service, firmware, physics)
                dive_s = self._fly(
                    gcs, controller, scenario, physics, service, firmware, paths, progress
                )
                if progress:
                    Progress(controller, scenario.duration_s).finish()
                self.versions.append(gcs.state.version)
                (run_dir / "firmware.json").write_text(
                    json.dumps(
                        {"version": gcs.state.version, "instance": n, "modes": gcs.state.modes,
                         "texts": gcs.state.texts[-200:]}, indent=1,
                    ) + "\n", encoding="utf-8",
                )  # fmt: skip
            finally:
                gcs.close()
            code = service.stop()
            if code != 0:
                raise FirmwareError(
                    f"{controller}: autopilot exited with {code}; see {service.log_path}"
                )
        if dive_record(raw, paths.flight, dive_s) == 0:
            raise FirmwareError(f"{controller}: the controller was never engaged; see {raw}")
        return paths

    def _prepare(self, gcs: GroundStation, firmware: Child, servo: int) -> None:
        """Wait until the firmware is ready, then set it up for a dive (module docstring)."""
        st = gcs.state
        boot_s = SLOW * 40.0  # origin set at about 23 s of vehicle time
        gcs.wait("EKF origin set", lambda: any("origin set" in t for _, t in st.texts), boot_s)
        gcs.wait("EKF healthy", lambda: st.ekf_flags & EKF_READY == EKF_READY, SLOW * 10)
        last = (math.nan, math.nan)
        while True:  # ground pressure calibrated: two reads a firmware second apart agree
            now = (gcs.read_param("BARO1_GND_PRESS"), gcs.read_param("BARO2_GND_PRESS"))
            if now == last:
                break
            last = now
            gcs.wait_time(st.time_boot_ms + 1000, SLOW * 5.0)
            if firmware.poll() is not None:
                raise FirmwareError(f"the firmware exited; see {firmware.log_path}")
        # the firmware's clock on this link at 50 Hz (the runner's view of vehicle time)
        gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 2, 20000)
        gcs.command(mavlink.MAV_CMD_DO_SEND_BANNER)  # the version STATUSTEXT, on this link
        with contextlib.suppress(FirmwareError):
            gcs.wait("version banner", lambda: bool(st.version), 5.0)
        gcs.set_param("BARO_SPEC_GRAV", SEA_WATER_SPEC_GRAV)
        function = int(gcs.read_param(f"SERVO{servo}_FUNCTION"))
        if function not in SET_SERVO_FUNCTIONS:  # e.g. a motor: DO_SET_SERVO is refused
            gcs.set_param(f"SERVO{servo}_FUNCTION", 0, mavlink.MAV_PARAM_TYPE_INT16)
        custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if gcs.command(mavlink.MAV_CMD_DO_SET_MODE, custom, ARDUSUB_MANUAL) != 0:
            raise FirmwareError("firmware: MANUAL mode refused")
        if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) != 0:
            raise FirmwareError(f"firmware: arming refused; texts {st.texts[-5:]}")
        gcs.wait("armed", lambda: st.armed, SLOW * 5.0)

    def _fly(
        self, gcs: GroundStation, controller: str, scenario: Scenario, physics: Child,
        service: Child, firmware: Child, paths: Any, progress: bool,
    ) -> float:  # fmt: skip
        """Start the dive and send the depth targets on the firmware's clock until the
        physics ends the scenario; returns the firmware's time (s) at the dive's start."""
        from auv_lab.experiment import Progress

        st = gcs.state
        targets = [e for e in scenario.events if e.kind == "depth_target"]
        for ev in (e for e in targets if e.time_s <= 0.0):
            gcs.depth_target(float(ev.params["depth_m"]))
        time.sleep(0.2)  # the target is in force before the controller takes over
        # The scenario's clock is the firmware's from the dive's start: the physics starts
        # it at the first frame after the signal, so the firmware's newest time heard here
        # before the signal is at or before it. Later targets go out when the firmware's
        # clock has passed their time: never before it in the record.
        dive_ms = st.time_boot_ms
        physics.signal(signal.SIGUSR1)
        gcs.engage(controller)
        pending = [e for e in targets if e.time_s > 0.0]
        bar = Progress(controller, scenario.duration_s) if progress else None
        deadline = time.monotonic() + SLOW * scenario.duration_s + 60.0
        while physics.poll() is None:
            _check_alive(service, firmware, None)
            t_s = (st.time_boot_ms - dive_ms) / 1000.0
            while pending and t_s >= pending[0].time_s:
                gcs.depth_target(float(pending.pop(0).params["depth_m"]))
            if bar is not None:
                bar.show(t_s)
            if time.monotonic() > deadline:
                raise FirmwareError(
                    f"{controller}: the scenario did not end in time; see {physics.log_path}"
                )
            time.sleep(0.005)
        if physics.poll() != 0:
            raise FirmwareError(
                f"{controller}: the physics exited with {physics.poll()}; see {physics.log_path}"
            )
        if DIVE_TEXT not in physics.output():
            raise FirmwareError(f"{controller}: the physics never started the dive")
        return dive_ms / 1000.0


def _check_alive(service: Child, firmware: Child, physics: Child | None) -> None:
    for child in (service, firmware, physics):
        if child is not None and child.poll() is not None:
            raise FirmwareError(
                f"{child.name} exited early with {child.poll()}; see {child.log_path}"
            )


def _wait_output(child: Child, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in child.output():
        if child.poll() is not None or time.monotonic() > deadline:
            raise FirmwareError(f"{child.name} did not start: {child.output()[-2000:]}")
        time.sleep(0.05)


def _service_config(
    controller: str, base: Path, out: Path, overrides: dict[str, Any] | None
) -> Path:
    """The service config for a firmware run: ``controller``, disengaged until the dive."""
    data = yaml.safe_load(base.read_text(encoding="utf-8")) or {}
    data.setdefault("control", {})["controller"] = controller
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    data["engaged"] = False
    out.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return out


def _depth_noise_m(vehicle_config: Path) -> float:
    from sitl.vehicle_config import load_vehicle

    return float(load_vehicle(vehicle_config).sensors.depth_noise_m)


__all__ = ["ENV_BINARY", "Firmware", "FirmwareError", "binary_from_env", "dive_record"]
