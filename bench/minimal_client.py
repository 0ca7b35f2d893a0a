"""The minimal pymavlink client the benchmarks put against ``auv-sitl --lockstep``.

It does the lockstep job of the service and nothing else: a HEARTBEAT (once, or every
``--heartbeat-s`` wall seconds), the given MAV_CMD_SET_MESSAGE_INTERVAL requests, and one
MAV_CMD_DO_SET_SERVO per SYSTEM_TIME (docs/contracts.md section 4), with a PWM that
changes every frame: the floor a full client is compared against. By default it decodes
only the SYSTEM_TIME of each datagram; ``--full-parse`` decodes every message with
``parse_buffer``, as a service does. Once the SITL has gone quiet for ``IDLE_END_S`` it
prints one ``client-result {json}`` line: frames, datagrams, simulated and wall seconds
between the first and the last frame it saw.

Run: ``python bench/minimal_client.py PORT [--rate MSG_ID:INTERVAL_US ...] [--full-parse]``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# The client gives up this long (wall s) after the last datagram: the SITL has exited.
IDLE_END_S = 1.0
RESULT_PREFIX = "client-result "
SERVO = 9  # the elevator output the service commands (output.servo default)


def frames(data: bytes) -> list[tuple[int, bytes]]:
    """(message id, frame bytes) of every MAVLink frame in a datagram, without decoding them."""
    out: list[tuple[int, bytes]] = []
    i, n = 0, len(data)
    while i + 8 <= n:
        if data[i] == mavlink.PROTOCOL_MARKER_V2:
            size = 12 + data[i + 1] + (13 if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0)
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif data[i] == mavlink.PROTOCOL_MARKER_V1:
            size, msg_id = 8 + data[i + 1], data[i + 5]
        else:
            break
        out.append((msg_id, data[i : i + size]))
        i += size
    return out


def client(
    port: int,
    rates: list[tuple[int, float]],
    *,
    full_parse: bool = False,
    heartbeat_s: float | None = None,
) -> dict[str, float]:
    """Serve the SITL on 127.0.0.1:``port`` until it goes quiet; returns the figures.

    ``rates`` is a list of (message id, interval in us) sent as SET_MESSAGE_INTERVAL once
    at start; ``heartbeat_s`` repeats the HEARTBEAT on the wall clock (None: once).
    """
    addr = ("127.0.0.1", port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(IDLE_END_S if heartbeat_s is None else min(IDLE_END_S, heartbeat_s))
    mav = mavlink.MAVLink(None, 1, 191)
    parser = mavlink.MAVLink(None, 1, 191)
    parser.robust_parsing = True

    def send(msg: mavlink.MAVLink_message) -> None:
        sock.sendto(msg.pack(mav), addr)
        mav.seq = (mav.seq + 1) & 0xFF

    def heartbeat() -> None:
        send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3,
            )
        )  # fmt: skip

    def system_times(data: bytes) -> list[mavlink.MAVLink_message]:
        if full_parse:
            msgs = parser.parse_buffer(data) or []
            return [m for m in msgs if m.get_type() == "SYSTEM_TIME"]
        return [
            parser.decode(bytearray(frame))
            for msg_id, frame in frames(data)
            if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
        ]

    heartbeat()
    next_hb = time.monotonic() + (heartbeat_s or 0.0)
    for msg_id, interval_us in rates:
        send(
            mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
            )
        )
    n_frames, datagrams = 0, 0
    first_ms = last_ms = 0
    t_first = t_last = t_data = time.monotonic()
    pwm = 1500
    while True:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            data = b""
        now = time.monotonic()
        if heartbeat_s is not None and now >= next_hb:
            heartbeat()
            next_hb += heartbeat_s
        if not data:
            if n_frames and now - t_data >= IDLE_END_S:
                break
            continue
        t_data = now
        datagrams += 1
        for msg in system_times(data):
            if not n_frames:
                first_ms, t_first = msg.time_boot_ms, now
            n_frames += 1
            last_ms, t_last = msg.time_boot_ms, now
            pwm = 1600 if pwm == 1400 else 1400  # something that changes every frame
            send(
                mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, SERVO, pwm, 0, 0, 0, 0, 0
                )
            )
    sock.close()
    return {
        "frames": n_frames,
        "datagrams": datagrams,
        "sim_s": (last_ms - first_ms) / 1000.0,
        "wall_s": t_last - t_first,
    }


def argv(
    port: int,
    rates: list[tuple[int, float]],
    *,
    full_parse: bool = False,
    heartbeat_s: float | None = None,
) -> list[str]:
    """The command line that runs :func:`client` as its own process."""
    out = [sys.executable, os.path.abspath(__file__), str(port)]
    out += [f"--rate={msg_id}:{interval_us:g}" for msg_id, interval_us in rates]
    if full_parse:
        out.append("--full-parse")
    if heartbeat_s is not None:
        out.append(f"--heartbeat-s={heartbeat_s:g}")
    return out


def result(output: str) -> dict[str, float]:
    """The figures from the client's printed output ({} if it printed none)."""
    for line in output.splitlines():
        if line.startswith(RESULT_PREFIX):
            return dict(json.loads(line[len(RESULT_PREFIX) :]))
    return {}


def _rate(text: str) -> tuple[int, float]:
    msg_id, _, interval = text.partition(":")
    return int(msg_id), float(interval)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("port", type=int)
    parser.add_argument("--rate", type=_rate, action="append", default=[])
    parser.add_argument("--full-parse", action="store_true")
    parser.add_argument("--heartbeat-s", type=float)
    args = parser.parse_args()
    got = client(args.port, args.rate, full_parse=args.full_parse, heartbeat_s=args.heartbeat_s)
    print(RESULT_PREFIX + json.dumps(got), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
