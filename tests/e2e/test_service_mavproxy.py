"""MAVProxy as the ground station, with its own `param show` / `param set` talking to the
service's component (1/191) -- the way a field engineer tunes it.

Two setups: the hand run of docs/usage.md (MAVProxy on the vehicle's ``--out`` link; the SITL
routes between its links as an ArduSub does, so the service is reached through the
vehicle), and MAVProxy as the router between service and vehicle (mavlink-router's
place on a companion computer)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_lab.processes import children, console_script, free_udp_port, start, wait_for

pytestmark = pytest.mark.e2e

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
REPO = Path(__file__).resolve().parents[2]


class MavProxy:
    """mavproxy.py with commands written to its stdin and its output in a file."""

    def __init__(self, master: str, out: str | None, log: Path, *extra: str) -> None:
        self.log_path = log
        self._log = open(log, "wb")  # noqa: SIM115 - closed in stop()
        argv = [sys.executable, str(MAVPROXY), f"--master={master}", *extra]
        if out is not None:
            argv += [
                f"--out={out}", "--no-state", "--default-modules=param",
                "--target-system=1", "--target-component=191",
            ]  # fmt: skip
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=self._log, stderr=subprocess.STDOUT,
            start_new_session=True, cwd=log.parent,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},  # its lines as they are printed
        )  # fmt: skip

    def command(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._log.close()


def _hand_run_commands() -> list[list[str]]:
    """The three commands of the hand run of docs/usage.md, split into words (comments dropped)."""
    text = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text.split("## Running the pieces by hand", 1)[1].split("```sh", 1)[1]
    lines = section.split("```", 1)[0].strip().splitlines()
    out = [shlex.split(line.split("#", 1)[0].rstrip(" &")) for line in lines]
    return [argv for argv in out if argv and argv[0] in ("auv-sitl", "autopilot", "mavproxy.py")]


def _with_ports(argv: list[str], ports: dict[int, int]) -> list[str]:
    """``argv`` with the hand run's well-known ports replaced by free ones."""
    out = []
    for word in argv:
        for old, new in ports.items():
            word = word.replace(f"127.0.0.1:{old}", f"127.0.0.1:{new}")
        out.append(word)
    return out


def _hand_run_mav_lines() -> list[tuple[str, str]]:
    """The ``MAV>`` lines of the hand-run section of docs/usage.md, in order: (command, comment)."""
    text = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text.split("## Running the pieces by hand", 1)[1].split("\n## ", 1)[0]
    out = []
    for line in section.splitlines():
        if line.startswith("MAV>"):
            command, _, comment = line.split("MAV>", 1)[1].partition("#")
            out.append((command.strip(), comment.strip()))
    return out


def _quoted(comment: str) -> re.Pattern[str] | None:
    """What a comment of the hand run quotes as MAVProxy's output ("..."), as a pattern: runs of
    spaces match any spacing, ``N`` any count."""
    m = re.search(r'"([^"]+)"', comment)
    if m is None:
        return None
    words = [r"\d+" if w == "N" else re.escape(w) for w in m.group(1).split()]
    return re.compile(r"\s+".join(words))


def _nvf_names(text: str) -> list[str]:
    return re.findall(r"NAMED_VALUE_FLOAT \{[^}]*name : (\w+)", text)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_the_hand_run_mavproxy_on_the_vehicles_out_link_reaches_the_service(
    tmp_path: Path,
) -> None:
    """The hand run's three commands as written (free ports), then its MAV> lines typed once
    each, as a user does: MAVProxy reads the service's table by MAVFTP without a time-out,
    shows and sets its parameters, watches its internals (every name the page lists) and
    stops, and a depth target it sends to 1/191 is flown. Each comment's quoted output is
    in MAVProxy's output."""
    sitl_cmd, service_cmd, mavproxy_cmd = _hand_run_commands()
    assert sitl_cmd[:1] == ["auv-sitl"] and "udpout:127.0.0.1:14550" in sitl_cmd
    assert mavproxy_cmd == ["mavproxy.py", "--master", "udpin:127.0.0.1:14550"]
    ports = {14550: free_udp_port(), 14560: free_udp_port()}
    record = tmp_path / "runs" / "flight.jsonl"
    record.parent.mkdir()  # docs/usage.md: `mkdir -p runs` once
    with children(tmp_path / "logs") as kids:
        sitl_argv = [*console_script("auv-sitl"), *_with_ports(sitl_cmd[1:], ports)]
        if "--listen" not in sitl_argv:  # the hand run relies on the default listen port
            sitl_argv += ["--listen", f"udpin:127.0.0.1:{ports[14560]}"]
        start(kids, "sitl", sitl_argv, tmp_path)
        svc_args = _with_ports(service_cmd[1:], ports)
        svc_args[svc_args.index("--record") + 1] = str(record)
        svc = start(kids, "autopilot", [*console_script("autopilot"), *svc_args], tmp_path)
        mp = MavProxy(f"udpin:127.0.0.1:{ports[14550]}", None, tmp_path / "mp.log")
        try:
            out = mp.output
            # Both components first: MAVProxy may retarget when it detects the vehicle
            # (1:1) after the service (1:191), which would undo `set target_component`.
            assert wait_for(
                lambda: "Detected vehicle 1:191" in out() and "Detected vehicle 1:1 " in out(), 20
            ), out()[-2000:]
            lines = _hand_run_mav_lines()
            commands = [c for c, _ in lines]
            assert commands[0] == "set target_component 191", commands
            watched_from = stopped_at = 0
            for command, comment in lines:
                before = len(out())
                mp.command(command)  # once: nothing is typed again
                since = lambda b=before: out()[b:]  # noqa: E731
                if command == "set target_component 191":
                    got = re.compile(r"Received \d+ parameters \(ftp\)")
                    assert wait_for(lambda g=got: g.search(out()), 20), out()[-2000:]
                elif command.startswith("param show AP_TARGET_M"):
                    got = re.compile(r"AP_TARGET_M\s+[-0-9.]+")
                    assert wait_for(lambda g=got, s=since: g.search(s()), 10), out()[-2000:]
                elif command.startswith("param set AP_TARGET_M"):
                    value = float(command.split()[-1])
                    want = f"Depth target {value:.2f} m (param)"
                    assert wait_for(lambda w=want, s=since: w in s(), 10), out()[-2000:]
                elif command == "watch NAMED_VALUE_FLOAT":
                    watched_from = before
                    promised = re.findall(r"\b(\w+),", comment.split(":", 1)[1])
                    assert {"s", "a1", "b", "pred_err", "ref_depth"} <= set(promised), comment
                    assert wait_for(
                        lambda p=promised, s=since: set(p) <= set(_nvf_names(s())), 15
                    ), out()[-2000:]
                elif command == "watch":
                    stopped_at = before
                elif command == "module load message":
                    assert wait_for(lambda s=since: "Loaded module message" in s(), 10)
                elif command.startswith("message SET_POSITION_TARGET_LOCAL_NED"):
                    depth = float(command.split()[9])
                    want = f"Depth target {depth:.2f} m (local_ned)"
                    assert wait_for(lambda w=want, s=since: w in s(), 10), out()[-2000:]
                else:
                    raise AssertionError(f"hand-run line not checked here: {command!r}")
                quoted = _quoted(comment)
                if quoted is not None:
                    assert wait_for(lambda q=quoted, s=since: q.search(s()), 10), (
                        comment,
                        since()[-2000:],
                    )
            assert watched_from and stopped_at > watched_from, commands

            def settled() -> bool:
                if not record.exists():
                    return False
                rows = [json.loads(x) for x in record.read_text().splitlines()[-60:]]
                return bool(rows) and all(
                    r["depth_m"] is not None and abs(r["depth_m"] - depth) < 0.3 for r in rows
                )

            # the GCS's depth target, reached and held for the last 3 s (60 ticks)
            assert wait_for(settled, 60, interval_s=0.5), record.read_text().splitlines()[-1]
            text = out()
            # `watch` stopped the stream: once MAVProxy had read the lines after it, none
            loaded = text.index("Loaded module message", stopped_at)
            assert _nvf_names(text[loaded:]) == [], text[loaded:][-2000:]
            assert "timed out" not in text and "FTP" not in text, text[-3000:]
            assert "AP:" in text  # the service's STATUSTEXT, shown by MAVProxy
        finally:
            mp.stop()
        _tuning_recipe(tmp_path, ports[14550])
        svc.signal(signal.SIGTERM)
        assert svc.wait(10) == 0


def _tuning_recipe(tmp_path: Path, gcs_port: int) -> None:
    """docs/usage.md's "Tuning live from a ground station" block, typed into a second MAVProxy."""
    text = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text.split("## Tuning live from a ground station", 1)[1].split("\n## ", 1)[0]
    block = section.split("```", 2)[1].strip().splitlines()
    argv = _with_ports(shlex.split(block[0]), {14550: gcs_port})
    assert argv[0] == "mavproxy.py"
    mp = MavProxy(argv[2], None, tmp_path / "mp_tuning.log", *argv[3:])
    out = mp.output
    try:
        lines = [x.split("MAV>", 1)[1].split("#", 1)[0].strip() for x in block[1:]]
        assert any(x.startswith("param set") for x in lines), lines
        # started with --target-component 191: it reads the table at once, by MAVFTP
        fetched = re.compile(r"Received \d+ parameters \(ftp\)")
        assert wait_for(lambda: fetched.search(out()), 20), out()[-2000:]
        for line in lines:
            words = line.split()
            if words[:2] == ["param", "show"]:
                mp.command(line)  # once
                want = re.compile(  # every AP_ parameter, in order (AP_GAINS between)
                    r"AP_CONTROLLER\s+[-0-9.]+\s+(?:AP_\w+\s+[-0-9.]+\s+)*AP_TARGET_M\s+[-0-9.]+"
                )
                assert wait_for(lambda w=want: w.search(out()), 10), out()[-2000:]
            elif words[:2] == ["param", "set"]:
                name, value = words[2], float(words[3])
                mp.command(line)
                shown = re.compile(rf"{name}\s+([-0-9.e+]+)")

                def has_value(n: str = name, v: float = value, pat: re.Pattern = shown) -> bool:
                    # PARAM_VALUE is a float32: 0.2 comes back as 0.20000000298...
                    return any(abs(float(x) - v) < 1e-5 for x in pat.findall(out()))

                deadline = time.monotonic() + 15.0
                while not has_value() and time.monotonic() < deadline:
                    time.sleep(1.0)  # until the service's PARAM_VALUE has come back
                    mp.command(f"param show {name}")
                assert has_value(), out()[-2000:]
        assert "Depth target 7.00 m (param)" in out(), out()[-2000:]
    finally:
        mp.stop()


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_lockstep_through_mavproxy_with_mavproxy_param_set(loop, tools) -> None:
    scen = tools.scenario_file(
        loop.tmp,
        "name: mavproxy\nduration_s: 60.0\nnoise: true\n"
        "initial: {depth_m: 5.0, pitch_deg: 0.0, speed_mps: 1.5}\nevents: []\n",
    )
    mp_port = free_udp_port()
    mp = MavProxy(
        f"udpin:127.0.0.1:{mp_port}", f"udpout:127.0.0.1:{loop.sitl_port}", loop.tmp / "mp.log"
    )
    try:
        svc = loop.service(port=mp_port, config={"target_depth_m": 5.0})
        # MAVProxy sees the service as 1:191 and fetches its whole parameter table
        assert wait_for(lambda: "Received" in mp.output() and "parameters" in mp.output(), 30), (
            mp.output()[-2000:]
        )
        mp.command("param show AP_TARGET_M")
        assert wait_for(lambda: "AP_TARGET_M      5.0" in mp.output(), 10), mp.output()[-2000:]
        mp.command("param set AP_TARGET_M 7")
        assert wait_for(lambda: "Depth target 7.00 m (param)" in mp.output(), 10), mp.output()[
            -2000:
        ]
        mp.command("param show AP_TARGET_M")
        assert wait_for(lambda: "AP_TARGET_M      7.0" in mp.output(), 10), mp.output()[-2000:]
        # now the vehicle: its whole run goes through MAVProxy in lockstep
        sitl = loop.sitl(scenario=scen)
        assert tools.finish(sitl, svc, 90) == 0, svc.output()[-3000:]
    finally:
        mp.stop()
    stats = tools.sitl_stats(sitl)
    assert stats["lockstep_timeouts"] <= 2, stats
    assert stats["cmd_set_message_interval"] >= 3  # the rate requests crossed MAVProxy too
    rows = [r for r in loop.rows() if not math.isnan(r["depth_m"]) and r["mode"] != "failsafe"]
    assert rows and all(r["target_depth_m"] == 7.0 for r in rows)
    tail = [r for r in rows if r["t_s"] > 45.0]
    assert tail and max(abs(r["depth_m"] - 7.0) for r in tail) < 0.2, tail[-1]
    assert time.monotonic() > 0
