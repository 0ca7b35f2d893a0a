"""The per-tick flight record: one JSON object per line (contracts section 5).

Fields, in this order (NaN and infinities are written as ``null``):

``t_s`` tick time (vehicle time in ``vehicle`` clock mode, monotonic seconds since
start in ``wall``), ``depth_m``, ``pitch_rad``, ``pitch_rate_radps`` (the
measurement used, ``null`` in failsafe when it was unusable), ``target_depth_m``,
``ref_depth_m``, ``ref_pitch_rad``, ``elevator_cmd_rad`` (what was sent, after
clamping), ``elevator_applied_rad`` (servo feedback, else the last command),
``s``, ``a1``, ``a2``, ``b``, ``pred_error`` (controller internals), ``controller``,
``mode`` (``control``, ``failsafe``, ``off``), ``failsafe_reason`` (``""`` unless
failsafe), ``lateness_s`` (tick start minus its deadline; in ``vehicle`` mode,
minus the frame's arrival), plus ``fallback`` (identifier fell back to the
nominal model), ``missed`` (deadlines skipped before this tick) and ``rejected``
(bad inputs rejected so far, every kind: ``Service.rejections()``).

The file is flushed at least every ``flush_s`` seconds (and on close), so a
crash or power loss loses at most about a second of flight.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

FIELDS = (
    "t_s",
    "depth_m",
    "pitch_rad",
    "pitch_rate_radps",
    "target_depth_m",
    "ref_depth_m",
    "ref_pitch_rad",
    "elevator_cmd_rad",
    "elevator_applied_rad",
    "s",
    "a1",
    "a2",
    "b",
    "pred_error",
    "controller",
    "mode",
    "failsafe_reason",
    "lateness_s",
    "fallback",
    "missed",
    "rejected",
)


_TEXT_FIELDS = ("controller", "mode", "failsafe_reason")


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_line(obj: Mapping[str, Any]) -> str:
    """``obj`` as one line of strict JSON, NaN and infinities as ``null``.

    The one encoder of the project's JSON Lines records (this flight record and the
    SITL's ground truth): the common all-finite row takes the fast path.
    """
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps({k: _clean(v) for k, v in obj.items()}, separators=(",", ":"))


class FlightRecord:
    """Append-only JSON Lines writer with a time-bounded flush."""

    def __init__(self, path: str, flush_s: float = 1.0, now: Any = time.monotonic) -> None:
        self.path = path
        self.flush_s = flush_s
        self._now = now
        self._file: IO[str] = open(path, "a", encoding="utf-8")  # noqa: SIM115 - close()
        self._last_flush = now()
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        """Append one tick; unknown keys are an error (the fields are a contract)."""
        extra = set(row) - set(FIELDS)
        if extra:
            raise KeyError(f"not flight-record fields: {sorted(extra)}")
        self._file.write(json_line({k: row.get(k) for k in FIELDS}) + "\n")
        self.rows += 1
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Flush when the last flush is ``flush_s`` old (called every tick and every second)."""
        now = self._now()
        if now - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        self._file.flush()
        self._last_flush = self._now()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


def iter_rows(path: str | Path) -> Iterator[dict[str, Any]]:
    """The sample rows of a JSON Lines record, ``null`` as NaN for numeric fields.

    Blank lines, summary lines without ``t_s`` (the SITL's final ``{"stats": ...}``) and a
    last line cut short by a crash are skipped.
    """
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                return  # the line being written when the process died
            raise
        if "t_s" not in obj:
            continue
        for k, v in obj.items():
            if v is None and k not in _TEXT_FIELDS:
                obj[k] = math.nan
        yield obj


def read(path: str | Path) -> list[dict[str, Any]]:
    """All rows of a flight record (``null`` becomes NaN for numeric fields)."""
    return list(iter_rows(path))


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """A record as numeric numpy columns (what :mod:`autopilot.metrics` takes).

    Text fields are left out; raises ValueError naming the file when it has no samples.
    """
    rows = read(path)
    if not rows:
        raise ValueError(f"{path}: record holds no samples")
    keys = [k for k, v in rows[0].items() if k not in _TEXT_FIELDS and not isinstance(v, str)]
    return {k: np.array([float(r.get(k, math.nan)) for r in rows], dtype=float) for k in keys}
