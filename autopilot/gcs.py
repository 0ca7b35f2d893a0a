"""The ground-station side (design §6.3): heartbeat, depth targets, parameters, internals, events.

The HEARTBEAT (``MAV_TYPE_ONBOARD_CONTROLLER``, a truthful ``system_status``,
``custom_mode`` the ``AP_CONTROLLER`` number); depth targets from the two
``SET_POSITION_TARGET_*`` messages, range-checked and published back; the parameter
protocol, every value as ``REAL32`` (angles in degrees, enums as their index), a refused
set answered with the unchanged value and a STATUSTEXT naming the bound; the same table by
MAVFTP (:mod:`auv_common.ftp`); ``NAMED_VALUE_FLOAT`` internals and chunked ``STATUSTEXT``.
Trust, in this order: with signing on, a request without a valid signature is refused,
counted (``refused_unsigned_<kind>`` / ``refused_badsig_<kind>``) and unanswered; then
``link.allowed_sysids``; then the range checks (docs/service.md "Security").

The parameter table (:func:`build_params`) is every setting declared ``live``, under the
MAVLink name declared beside it; a live setting without one, a name over 16 characters or
a duplicate is an error naming it when the table is built (docs/parameters.md).
"""

from __future__ import annotations

import math
import struct
import time
import typing
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.config import LinkConfig, ServiceConfig
from autopilot.control.config import CONTROLLERS
from autopilot.link import mavlink
from autopilot.logs import RateLimit, Waiting
from autopilot.signing import signature_state
from auv_common.ftp import ParamFtp, pack_params
from auv_common.settings import ParamInfo, get_path, iter_params
from auv_common.wire import param_id_bytes, param_id_text

CONTROLLER_CHOICES = ("off", *CONTROLLERS)  # AP_CONTROLLER: 0 off, 1 asmc, 2 smc, 3 pid
PARAM_NAME_MAX = 16
NVF_NAME_MAX = 10
STATUSTEXT_LEN = 50
STATUSTEXT_RATE_HZ = 5.0  # the service's own events (failsafe, targets, restarts)
STATUSTEXT_BURST = 10
STATUSTEXT_PENDING_MAX = 64  # own events waiting for that budget (autopilot.logs.Waiting)
ANSWER_RATE_HZ = 2.0  # STATUSTEXT answering one sender's requests ("Unknown parameter"...)
ANSWER_BURST = 10
# Parameter changes applied per sender system: beyond this a valid PARAM_SET is refused
# (answered with the unchanged value, counted param_rejected and set_over_budget) before
# the config is rebuilt and checked, the costly part, so a flood of valid sets (10k/s
# would fill the receive queue: a false "heartbeat lost") costs little. A ground station
# loading a parameter file sends far fewer.
SET_RATE_HZ = 50.0
SET_BURST = 100
PARAM_LIST_MIN_S = 1.0  # a repeated PARAM_REQUEST_LIST within this is ignored (counted)
REFUSED_LOG_S = 10.0  # refused unsigned requests are logged at most this often (with counts)
# PARAM_SET param_type -> struct format of the integer held in the float field's low bytes
# (MAVLink byte-wise encoding, as PX4 and QGroundControl use it); REAL32 is the float.
BYTEWISE = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}  # fmt: skip
PARAM_TYPE_NAMES = {
    getattr(mavlink, n): n[len("MAV_PARAM_TYPE_") :]
    for n in dir(mavlink)
    if n.startswith("MAV_PARAM_TYPE_") and n != "MAV_PARAM_TYPE_ENUM_END"
}

F32_EPS = 1.2e-7  # relative rounding of a float32 (2^-23): what a REAL32 keeps of a value

# Special (non-config) parameter keys.
KEY_CONTROLLER = "controller"
KEY_TARGET = "target_depth_m"


@dataclass(frozen=True)
class ParamDef:
    """One MAVLink parameter and the setting behind it."""

    name: str  # MAVLink param_id, <= 16 characters
    key: str  # dotted ServiceConfig key, or KEY_CONTROLLER / KEY_TARGET
    kind: type  # float, int, bool or str (enum)
    unit: str  # unit on the wire
    lo: float | None  # bounds on the wire (None = unbounded)
    hi: float | None
    scale: float = 1.0  # wire value = stored value * scale
    choices: tuple[str, ...] | None = None
    index: int | None = None  # element of a tuple setting
    doc: str = ""
    bounds: tuple[float | None, float | None] = (None, None)  # declared, stored unit

    def to_wire(self, stored: Any) -> float:
        """The REAL32 value a GCS sees for a stored value."""
        if self.choices is not None:
            return float(self.choices.index(stored))
        if self.kind is bool:
            return 1.0 if stored else 0.0
        if stored is None:
            return math.nan
        return float(stored) * self.scale

    def wire_value(self, raw: bytes, param_type: int) -> float:
        """The number a PARAM_SET carries, decoded by its declared ``param_type``.

        ``raw`` is the 4 bytes of the ``param_value`` field. REAL32: the float. An integer
        type (UINT8..INT32): the integer in the field's low bytes (MAVLink byte-wise
        encoding), accepted only for integer, boolean and enum parameters. Anything else
        (a float parameter sent as an integer, REAL64, INT64, an unknown type) is refused
        with a ValueError naming the type: decoding it as a float would turn INT32 10 into
        1.4e-44.
        """
        if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
            return float(struct.unpack("<f", raw)[0])
        name = PARAM_TYPE_NAMES.get(param_type, str(param_type))
        fmt = BYTEWISE.get(param_type)
        integral = self.kind in (int, bool) or self.choices is not None
        if fmt is None or not integral:
            raise ValueError(f"{self.name}: param_type {name} refused (REAL32 expected)")
        size = struct.calcsize(fmt)
        value = struct.unpack_from(fmt, raw)[0]
        rest = raw[size:]
        # The bytes past the type must be zero (or, for a signed type, its sign extension):
        # otherwise the field does not hold a value of the declared type.
        if rest.strip(b"\0") and not (value < 0 and rest == b"\xff" * len(rest)):
            raise ValueError(f"{self.name}: the value bytes {raw.hex()} are not a {name}")
        return float(value)

    def from_wire(self, value: float) -> Any:
        """The stored value for a wire value, or a ValueError naming the bound."""
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: {value} is not a finite number")
        if self.choices is not None:
            i = round(value)
            if abs(value - i) > 1e-6 or not 0 <= i < len(self.choices):
                opts = ", ".join(f"{k}={c}" for k, c in enumerate(self.choices))
                raise ValueError(f"{self.name}: {value:g} is not one of {opts}")
            return self.choices[i]
        if self.kind is bool:
            if value not in (0.0, 1.0):
                raise ValueError(f"{self.name}: {value:g} is not 0 or 1")
            return value == 1.0
        # A REAL32 carries a bound only to its float32 rounding (0.01 arrives as 0.0099999998):
        # within it, the value is the declared bound itself, so a GCS can set a minimum.
        if self.lo is not None and value <= self.lo + F32_EPS * max(1.0, abs(self.lo)):
            if value < self.lo - F32_EPS * max(1.0, abs(self.lo)):
                raise ValueError(f"{self.name}: {value:g} is below the minimum {self.lo:g}")
            if self.bounds[0] is not None:
                return self.bounds[0]
        if self.hi is not None and value >= self.hi - F32_EPS * max(1.0, abs(self.hi)):
            if value > self.hi + F32_EPS * max(1.0, abs(self.hi)):
                raise ValueError(f"{self.name}: {value:g} is above the maximum {self.hi:g}")
            if self.bounds[1] is not None:
                return self.bounds[1]
        if self.kind is int:
            i = round(value)
            if abs(value - i) > 1e-6:
                raise ValueError(f"{self.name}: {value:g} is not an integer")
            return i
        return value / self.scale


def _def_from_info(info: ParamInfo, name: str, key: str, index: int | None = None) -> ParamDef:
    scale, unit = 1.0, info.unit
    if key.endswith("_rad"):
        scale, unit = 180.0 / math.pi, "deg"
    lo = None if info.lo is None else info.lo * scale
    hi = None if info.hi is None else info.hi * scale
    kind = info.kind
    if typing_origin_is_tuple(kind):
        kind = float
    return ParamDef(
        name, key, kind, unit, lo, hi, scale, info.choices, index, info.doc, (info.lo, info.hi)
    )


def typing_origin_is_tuple(tp: Any) -> bool:
    """Whether ``tp`` is a ``tuple[...]`` annotation."""
    return typing.get_origin(tp) is tuple


def build_params(cfg: ServiceConfig) -> list[ParamDef]:
    """The MAVLink parameter table for ``cfg`` (names unique, <= 16 characters).

    Every live setting of ``cfg``'s class is in it under its declared name; a live setting
    declared without one is a ValueError listing each such key."""
    taken: set[str] = set()
    out: list[ParamDef] = []

    def add(d: ParamDef) -> None:
        if len(d.name) > PARAM_NAME_MAX or d.name in taken:
            raise ValueError(f"{d.key}: parameter name {d.name!r} too long or duplicated")
        taken.add(d.name)
        out.append(d)

    infos = [i for i in iter_params(type(cfg)) if i.live]
    unnamed = [i.key for i in infos if i.mavlink is None]
    if unnamed:
        raise ValueError(
            "live settings without a MAVLink name (declare param(..., mavlink=...)): "
            + ", ".join(unnamed)
        )
    controller = next(i for i in infos if i.key == "control.controller")
    add(
        ParamDef(
            controller.mavlink_names()[0],
            KEY_CONTROLLER,
            str,
            "",
            None,
            None,
            choices=CONTROLLER_CHOICES,
            doc="0 off (elevator at trim), 1 asmc, 2 smc, 3 pid",
        )
    )
    g = cfg.gcs
    add(
        ParamDef(
            "AP_TARGET_M",
            KEY_TARGET,
            float,
            "m",
            g.target_min_m,
            g.target_max_m,
            doc="depth target (down positive), also set by SET_POSITION_TARGET_*",
        )
    )
    # Every setting declared live (docs/service.md "Parameters"), in declaration order, under
    # the MAVLink name declared beside it; the controller choice is AP_CONTROLLER above.
    for info in infos:
        if info.key == "control.controller":
            continue
        if typing_origin_is_tuple(info.kind):
            names = info.mavlink_names(len(get_path(cfg, info.key)))
            for i, name in enumerate(names):
                add(_def_from_info(info, name, info.key, index=i))
            continue
        if info.kind not in (float, int, bool, str):
            continue
        add(_def_from_info(info, info.mavlink_names()[0], info.key))
    return out


def stored_value(d: ParamDef, cfg: ServiceConfig, engaged: bool, target_m: float) -> Any:
    """The current stored value of parameter ``d``."""
    if d.key == KEY_CONTROLLER:
        return cfg.control.controller if engaged else "off"
    if d.key == KEY_TARGET:
        return target_m
    value = get_path(cfg, d.key)
    if d.index is not None:
        return value[d.index] if d.index < len(value) else math.nan
    return value


class Gcs:
    """Encodes and decodes the GCS-facing messages; the service decides what they mean."""

    def __init__(
        self,
        link: Any,
        cfg: LinkConfig,
        params: list[ParamDef],
        *,
        owner: Any,
        log: Any = None,
    ) -> None:
        self.link = link
        self.sysid = cfg.source_system
        self.compid = cfg.source_component
        self.allowed = set(cfg.allowed_sysids)
        self.signed_only = cfg.signing_key_file is not None
        self.params = params  # the table (:func:`build_params`): fixed for the run
        self.by_name = {p.name: p for p in self.params}
        # The owner of what a ground station changes (autopilot.live.LiveSettings):
        # param_set(d, value) and target(depth_m, source) answer with an error text or
        # None; state() is (config, engaged, target) for the published values.
        self.owner = owner
        self.log = log
        self.stats: Counter[str] = Counter()
        self._statustext_id = 0
        # STATUSTEXT budgets: the service's own events have theirs, and each sender the
        # one its requests' answers are charged to, so no sender can use up the budget the
        # failsafe messages need (a flapping sensor cannot flood the link either).
        self._events = Waiting(RateLimit(STATUSTEXT_RATE_HZ, STATUSTEXT_BURST),
                               STATUSTEXT_PENDING_MAX, self.stats, "statustext")  # fmt: skip
        self._answers: dict[int, RateLimit] = {}
        self._sets: dict[int, RateLimit] = {}
        self._last_list_s = -1e9
        self._refused_log_s = -1e9
        # MAVFTP: the parameter table as @PARAM/param.pck (auv_common/ftp.py)
        self.ftp = ParamFtp(link.send, self.param_file, self.stats)

    # --------------------------------------------------------------- receive
    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        if ts not in (self.sysid, 0):
            return False
        return tc in (None, 0, self.compid)

    def _allowed(self, msg: Any) -> bool:
        if self.allowed and msg.get_srcSystem() not in self.allowed:
            self.stats["rejected_sysid"] += 1
            return False
        return True

    def handle(self, msg: Any) -> bool:
        """Handle ``msg`` if it is a GCS request for us; True when it was one.

        A request without a valid signature (signing on) or from a system outside
        ``link.allowed_sysids`` is counted and gets no answer at all: nothing it sends
        can make the service send anything."""
        kind = msg.get_type()
        if kind not in _HANDLERS or not self._for_us(msg):
            return False
        if self.signed_only:
            state = signature_state(msg)
            if state != "signed":
                self._refuse_unsigned(msg, kind, state)
                return True
        if not self._allowed(msg):
            return True
        _HANDLERS[kind](self, msg)
        return True

    def _refuse_unsigned(self, msg: Any, kind: str, state: str) -> None:
        """No reply (an unauthenticated sender gets nothing, and cannot use up the STATUSTEXT
        budget that failsafe events need); counted, and logged at most every 10 s."""
        key = f"refused_{state}_{_KIND_GROUP[kind]}"
        self.stats[key] += 1
        now = time.monotonic()
        if self.log is not None and now - self._refused_log_s >= REFUSED_LOG_S:
            self._refused_log_s = now
            refused = {k: v for k, v in self.stats.items() if k.startswith("refused_")}
            self.log.warning(
                "request without a valid signature refused",
                type=kind,
                sysid=msg.get_srcSystem(),
                compid=msg.get_srcComponent(),
                **refused,
            )

    def _param_request_list(self, msg: Any) -> None:
        now = time.monotonic()
        if now - self._last_list_s < PARAM_LIST_MIN_S:
            self.stats["param_list_throttled"] += 1
            return
        self._last_list_s = now
        self.stats["param_list"] += 1
        for i in range(len(self.params)):
            self.send_param(i)

    def _param_request_read(self, msg: Any) -> None:
        self.stats["param_read"] += 1
        if 0 <= msg.param_index < len(self.params):
            self.send_param(msg.param_index)
            return
        name = param_id_text(msg.param_id).strip()
        d = self.by_name.get(name)
        if d is None:
            self.stats["param_unknown"] += 1
            self.answer(msg, mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
            return
        self.send_param(self.params.index(d))

    def _param_set(self, msg: Any) -> None:
        self.stats["param_set"] += 1
        name = param_id_text(msg.param_id).strip()
        d = self.by_name.get(name)
        if d is None:
            self.stats["param_unknown"] += 1
            self.answer(msg, mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
            return
        try:
            wire = d.wire_value(_param_bytes(msg), int(msg.param_type))
            value = d.from_wire(wire)  # errors start with the name
            sysid = msg.get_srcSystem()
            if _budget(self._sets, sysid, SET_RATE_HZ, SET_BURST):
                error = self.owner.param_set(d, value)
            else:
                self.stats["set_over_budget"] += 1
                error = f"more than {SET_RATE_HZ:g} changes a second from system {sysid}"
            if error:
                error = f"{name}: {error}"
        except ValueError as exc:
            error = str(exc)
        if error:
            self.stats["param_rejected"] += 1
            self.answer(msg, mavlink.MAV_SEVERITY_WARNING, error)
        else:
            self.stats["param_accepted"] += 1
        self.send_param(self.params.index(d))

    def _set_position_local(self, msg: Any) -> None:
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self._reject_target(msg, f"frame {msg.coordinate_frame} (use MAV_FRAME_LOCAL_NED)")
            return
        if msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            self._reject_target(msg, "z ignored by type_mask")
            return
        self._target(msg, float(msg.z), "local_ned")

    def _set_position_global(self, msg: Any) -> None:
        if msg.coordinate_frame not in _GLOBAL_FRAMES:
            self._reject_target(msg, f"frame {msg.coordinate_frame} (use a relative-alt frame)")
            return
        if msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            self._reject_target(msg, "alt ignored by type_mask")
            return
        self._target(msg, -float(msg.alt), "global_int")

    def _target(self, msg: Any, depth_m: float, source: str) -> None:
        self.stats["targets"] += 1
        error = self.owner.target(depth_m, source)
        if error:
            self._reject_target(msg, error)
        self.send_param_named("AP_TARGET_M")  # the target now (or still) in force

    def _reject_target(self, msg: Any, why: str) -> None:
        self.stats["targets_rejected"] += 1
        self.answer(msg, mavlink.MAV_SEVERITY_WARNING, f"Depth target refused: {why}")

    def _command_long(self, msg: Any) -> None:
        # Nothing is commanded through COMMAND_LONG yet: say so, as MAVLink expects.
        self.stats["commands_unsupported"] += 1
        ack = mavlink.MAVLink_command_ack_message(
            msg.command, mavlink.MAV_RESULT_UNSUPPORTED, 0, 0,
            msg.get_srcSystem(), msg.get_srcComponent(),
        )  # fmt: skip
        self.link.send(ack)

    # ------------------------------------------------------------------ send
    def param_file(self) -> bytes:
        """The table as MAVFTP serves it (``@PARAM/param.pck``): PARAM_VALUE's values."""
        cfg, engaged, target = self.owner.state()
        values = [d.to_wire(stored_value(d, cfg, engaged, target)) for d in self.params]
        return pack_params([d.name for d in self.params], values)

    def send_param(self, index: int) -> None:
        d = self.params[index]
        cfg, engaged, target = self.owner.state()
        value = d.to_wire(stored_value(d, cfg, engaged, target))
        self.link.send(
            mavlink.MAVLink_param_value_message(
                param_id_bytes(d.name),
                value,
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(self.params),
                index,
            )
        )

    def send_param_named(self, name: str) -> None:
        """Publish one parameter (after it changed for another reason than PARAM_SET)."""
        d = self.by_name[name]
        self.send_param(self.params.index(d))

    def heartbeat(self, system_status: int, custom_mode: int) -> None:
        """Our HEARTBEAT (1 Hz), after the waiting own events the budget allows (every one
        before the POWEROFF heartbeat: the last words)."""
        self.flush_events(all_now=system_status == mavlink.MAV_STATE_POWEROFF)
        self.link.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                custom_mode,
                system_status,
                3,
            )
        )

    def statustext(self, severity: int, text: str) -> None:
        """One of the service's own events as STATUSTEXT (failsafe, target, restart...).

        At most ``STATUSTEXT_RATE_HZ`` on average (bursts of ``STATUSTEXT_BURST``), a budget
        no request can touch (:meth:`answer` has its own per sender); one over it waits
        (:class:`autopilot.logs.Waiting`: delayed, not lost; the log has every event)."""
        self._events.add(severity, text)
        self.flush_events()

    def flush_events(self, *, all_now: bool = False) -> None:
        """Send the waiting own events the budget allows now (``all_now``: every one)."""
        for severity, text in self._events.due(all_now):
            self._send_statustext(severity, text)

    def answer(self, request: Any, severity: int, text: str) -> None:
        """A STATUSTEXT answering ``request`` (a refusal, an unknown name), charged to its
        sender's own budget (``ANSWER_RATE_HZ``, bursts of ``ANSWER_BURST``; beyond it
        counted ``answer_suppressed``): a flood of bad requests costs that sender its
        answers, never the failsafe messages."""
        if not _budget(self._answers, request.get_srcSystem(), ANSWER_RATE_HZ, ANSWER_BURST):
            self.stats["answer_suppressed"] += 1
            return
        self._send_statustext(severity, text)

    def _send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT, chunked (MAVLink 2 id/chunk_seq) when longer than 50 characters."""
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            self.link.send(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            self.link.send(
                mavlink.MAVLink_statustext_message(severity, chunk, self._statustext_id, seq)
            )

    def named_values(self, time_boot_ms: int, values: dict[str, float]) -> None:
        for name, value in values.items():
            if len(name) > NVF_NAME_MAX:
                raise ValueError(f"NAMED_VALUE_FLOAT name {name!r} longer than 10")
            self.link.send(
                mavlink.MAVLink_named_value_float_message(
                    time_boot_ms & 0xFFFFFFFF, name.encode("ascii"), float(value)
                )
            )

    def position_target(self, time_boot_ms: int, depth_m: float) -> None:
        """Publish the adopted depth target (only z is meaningful)."""
        mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
        self.link.send(
            mavlink.MAVLink_position_target_local_ned_message(
                time_boot_ms & 0xFFFFFFFF, mavlink.MAV_FRAME_LOCAL_NED, mask,
                0.0, 0.0, depth_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            )
        )  # fmt: skip


def _budget(limits: dict[int, RateLimit], sysid: int, rate_hz: float, burst: float) -> bool:
    """One event of system ``sysid`` against its own :class:`RateLimit` in ``limits``
    (sysids are 1..255, so the table stays small)."""
    limit = limits.get(sysid)
    if limit is None:
        limit = limits[sysid] = RateLimit(rate_hz, burst)
    return limit.allow()


def _param_bytes(msg: Any) -> bytes:
    """The 4 bytes of a PARAM_SET's ``param_value`` field as they came on the wire: the
    payload's first field, read from the frame (a trimmed MAVLink 2 payload is zero-padded;
    re-packing the decoded float could alter a NaN bit pattern)."""
    buf = msg.get_msgbuf() if hasattr(msg, "get_msgbuf") else None
    if buf:
        start = mavlink.HEADER_LEN_V2 if buf[0] == mavlink.PROTOCOL_MARKER_V2 else 6
        return bytes(buf[start : start + min(4, buf[1])]).ljust(4, b"\0")
    return struct.pack("<f", float(msg.param_value))


_GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
_KIND_GROUP = {
    "PARAM_REQUEST_LIST": "param_read",
    "PARAM_REQUEST_READ": "param_read",
    "PARAM_SET": "param_set",
    "SET_POSITION_TARGET_LOCAL_NED": "target",
    "SET_POSITION_TARGET_GLOBAL_INT": "target",
    "COMMAND_LONG": "command",
    "FILE_TRANSFER_PROTOCOL": "param_read",
}
_HANDLERS: dict[str, Callable[[Gcs, Any], None]] = {
    "PARAM_REQUEST_LIST": Gcs._param_request_list,
    "PARAM_REQUEST_READ": Gcs._param_request_read,
    "PARAM_SET": Gcs._param_set,
    "SET_POSITION_TARGET_LOCAL_NED": Gcs._set_position_local,
    "SET_POSITION_TARGET_GLOBAL_INT": Gcs._set_position_global,
    "COMMAND_LONG": Gcs._command_long,
    "FILE_TRANSFER_PROTOCOL": lambda gcs, msg: gcs.ftp.handle(msg),
}
