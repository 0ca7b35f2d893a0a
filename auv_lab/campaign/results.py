"""results.csv (one row per case x controller) and summary.json (share per controller).

The table is appended as each case finishes, so an interrupted campaign keeps every
finished case and ``--resume`` runs only the missing ones.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from auv_lab.spec import COUPLED_RATIO, CRITERIA

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson(passed: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a share ``passed / n`` (NaN, NaN when ``n`` is 0).

    Unlike the normal approximation it stays inside [0, 1] and is honest at 0 % and
    100 %, where campaigns often are (a baseline that never passes).
    """
    if n <= 0:
        return math.nan, math.nan
    p = passed / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if passed == 0 else max(0.0, centre - half)  # exact ends (no rounding residue)
    hi = 1.0 if passed == n else min(1.0, centre + half)
    return lo, hi


def cell(value: Any) -> str:
    """One CSV cell: booleans as true/false, floats in full precision, None as empty."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def as_cells(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, str]]:
    """Rows as results.csv holds them (what :func:`summarize` and the report read)."""
    return [{k: cell(v) for k, v in row.items()} for row in rows]


class ResultsTable:
    """results.csv in ``out_dir``: header on creation, rows appended and flushed per case."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path = path
        self.header = list(header)
        new = not path.exists() or path.stat().st_size == 0
        self._file = open(path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - close()
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(self.header)
            self._file.flush()

    def append(self, rows: Iterable[Mapping[str, Any]]) -> None:
        for row in rows:
            self._writer.writerow([cell(row.get(k)) for k in self.header])
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of a results.csv (a torn last line, from a kill, is dropped)."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        rows = [dict(zip(header, r, strict=True)) for r in reader if len(r) == len(header)]
    return header, rows


def complete_cases(rows: Sequence[Mapping[str, str]], controllers: Sequence[str]) -> set[int]:
    """Cases that have a row for every controller."""
    seen: dict[int, set[str]] = {}
    for r in rows:
        seen.setdefault(int(r["case"]), set()).add(r["controller"])
    return {c for c, names in seen.items() if set(controllers) <= names}


def number(text: str) -> float:
    """A numeric cell as float (NaN when empty)."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def summarize(rows: Sequence[Mapping[str, str]], controllers: Sequence[str]) -> dict[str, Any]:
    """Per controller: cases, passed, share with its 95 % Wilson interval, errors, how
    many runs failed each criterion, how many raised the authority monitor's ``lost``
    (every campaign plant is healthy, so each one is a false alarm), and how many plants
    cannot meet their settling limit within the pitch limit at all (``attainable`` false:
    auv_lab.spec.pitch_limited_settling_s) with the passes among the others, and how many
    plants have a heave coupling ratio of 1 or more (``coupled``: the Munk moment of 0.1 m/s
    of heave is at least the whole fin's, auv_lab.spec.heave_coupling_ratio) with the passes
    among them."""
    out: dict[str, Any] = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        coupled = [r for r in mine if number(r.get("heave_coupling_ratio", "")) >= COUPLED_RATIO]
        n = len(mine)
        passed = sum(r["passed"] == "true" for r in mine)
        lo, hi = wilson(passed, n)
        out[name] = {
            "cases": n,
            "passed": passed,
            "share": passed / n if n else None,
            "wilson95": [lo, hi] if n else None,
            "errors": sum(bool(r["error"]) for r in mine),
            "authority_lost": sum(r.get("authority_lost") == "true" for r in mine),
            "unattainable": sum(r.get("attainable") == "false" for r in mine),
            "passed_of_attainable": sum(
                r["passed"] == "true" for r in mine if r.get("attainable") == "true"
            ),
            "coupled": len(coupled),
            "passed_coupled": sum(r["passed"] == "true" for r in coupled),
            "failed": {
                c: sum(r.get(f"pass_{c}") == "false" for r in mine if not r["error"])
                for c in CRITERIA
            },
        }
    return out


def write_json(path: Path, data: Any) -> Path:
    """JSON with NaN/inf written as null."""

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    path.write_text(json.dumps(clean(data), indent=2) + "\n", encoding="utf-8")
    return path
