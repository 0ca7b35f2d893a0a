"""The flight-record format: its fields, the one JSON Lines encoder and the readers.

Shared by the onboard writer (:mod:`autopilot.record`), the SITL's ground truth and the
offline lab (metrics, reports, campaigns). The fields are described in
:mod:`autopilot.record` and in docs/contracts.md section 5.

A record may be a *rotated set* (the onboard writer's size budget, ``record.max_mb``):
the file named by the path first, then ``STEM.0001.SUFFIX``, ``STEM.0002.SUFFIX``, ...
beside it (:func:`segment_path`); the oldest may have been deleted (``record.keep``).
The readers take the path and read every file of the set that exists, in order.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

FIELDS = (
    "t_s",
    "vehicle_time_s",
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
    "law_scale",
    "drift_mps",
    "controller",
    "mode",
    "failsafe_reason",
    "lateness_s",
    "fallback",
    "identifier_change",
    "speed_mps",
    "authority_health",
    "authority_effectiveness",
    "missed",
    "rejected",
    "command_fate",
    "input_event",
)


_TEXT_FIELDS = (
    "controller", "mode", "failsafe_reason", "identifier_change", "command_fate", "input_event",
)  # fmt: skip


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# One encoder for every line: json.dumps with non-default options builds a new
# JSONEncoder per call (a few microseconds of a flight-record write).
_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def json_line(obj: Mapping[str, Any]) -> str:
    """``obj`` as one line of strict JSON, NaN and infinities as ``null``.

    The one encoder of the project's JSON Lines records (this flight record and the
    SITL's ground truth): the common all-finite row takes the fast path.
    """
    try:
        return _ENCODE(obj)
    except ValueError:
        return _ENCODE({k: _clean(v) for k, v in obj.items()})


def segment_path(path: str | Path, index: int) -> Path:
    """File ``index`` of the rotated set named by ``path`` (0 is ``path`` itself)."""
    path = Path(path)
    if index == 0:
        return path
    return path.with_name(f"{path.stem}.{index:04d}{path.suffix}")


def segment_index(path: str | Path, candidate: str | Path) -> int | None:
    """The index of ``candidate`` in the rotated set named by ``path``, None if not in it."""
    path, candidate = Path(path), Path(candidate)
    if candidate.parent != path.parent:
        return None
    if candidate.name == path.name:
        return 0
    pattern = re.escape(path.stem) + r"\.(\d{4,})" + re.escape(path.suffix)
    match = re.fullmatch(pattern, candidate.name)
    return int(match.group(1)) if match else None


def record_files(path: str | Path) -> list[Path]:
    """The files of the rotated set named by ``path`` that exist, oldest first."""
    path = Path(path)
    directory = path.parent
    try:
        names = [p for p in directory.iterdir() if p.name.startswith(path.stem)]
    except OSError:
        return []
    indexed = [(i, p) for p in names if (i := segment_index(path, p)) is not None]
    return [p for _, p in sorted(indexed)]


class CutLineWarning(UserWarning):
    """A record line that is not a whole JSON object (a row cut short) was skipped."""


class Rows(list):  # type: ignore[type-arg]
    """The rows :func:`read` returns; ``cut_lines`` names every line skipped as cut
    (``file:line``), empty for a whole record."""

    cut_lines: list[str]


def iter_rows(path: str | Path, cut: list[str] | None = None) -> Iterator[dict[str, Any]]:
    """The sample rows of a JSON Lines record (every file of a rotated set, in order),
    ``null`` as NaN for numeric fields.

    Blank lines and summary lines without ``t_s`` (the SITL's final ``{"stats": ...}``)
    are skipped. A line that is not a whole JSON object, a row cut short by a crash, a
    power cut or a full disk (at the end of a file, or, written by an older writer, with
    rows appended after it) is skipped too, every complete row kept: each is named in
    ``cut`` (when given) and in a :class:`CutLineWarning`.
    """
    files = record_files(path) or [Path(path)]  # none: open() names the missing file
    for file in files:
        yield from _iter_file(file, cut)


def _iter_file(path: Path, cut: list[str] | None) -> Iterator[dict[str, Any]]:
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            obj = None
        if not isinstance(obj, dict):
            where = f"{path}:{i + 1}"
            if cut is not None:
                cut.append(where)
            warnings.warn(f"{where}: cut line skipped ({len(line)} bytes)", CutLineWarning,
                          stacklevel=3)  # fmt: skip
            continue
        if "t_s" not in obj:
            continue
        for k, v in obj.items():
            if v is None and k not in _TEXT_FIELDS:
                obj[k] = math.nan
        yield obj


def read(path: str | Path) -> Rows:
    """All complete rows of a flight record (``null`` becomes NaN for numeric fields); a
    cut line is skipped, warned about and named in the result's ``cut_lines``."""
    cut: list[str] = []
    rows = Rows(iter_rows(path, cut))
    rows.cut_lines = cut
    return rows


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """A record as numeric numpy columns (what :mod:`auv_lab.metrics` takes).

    Text fields are left out; raises ValueError naming the file when it has no samples.
    """
    rows = read(path)
    if not rows:
        raise ValueError(f"{path}: record holds no samples")
    keys = [k for k, v in rows[0].items() if k not in _TEXT_FIELDS and not isinstance(v, str)]
    return {k: np.array([float(r.get(k, math.nan)) for r in rows], dtype=float) for k in keys}
