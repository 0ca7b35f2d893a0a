"""Run a campaign on Dask: one task per case, rows written as cases finish.

By default a ``distributed.LocalCluster`` on loopback with one single-threaded worker
process per core (the in-process loop is pure Python and holds the GIL, so processes,
not threads, give the parallelism). With ``scheduler="tcp://HOST:PORT"`` the tasks go to
an existing cluster (``dask scheduler`` and ``dask worker`` processes, which need this
package installed). Dask is imported only here and only when a campaign runs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auv_lab.campaign.case import MODES, columns, draw, run_case
from auv_lab.campaign.config import Campaign, plain
from auv_lab.campaign.results import (
    ResultsTable,
    complete_cases,
    read_rows,
    summarize,
    write_json,
)


class CampaignError(RuntimeError):
    """The campaign cannot run as asked (the message says why and what to do)."""


class Progress:
    """Cases done, passed so far per controller, ETA: a bar on a terminal, else a line
    per tenth of the campaign (logs, CI)."""

    def __init__(self, total: int, controllers: Sequence[str], quiet: bool = False) -> None:
        self.total = total
        self.done = 0
        self.passed = dict.fromkeys(controllers, 0)
        self.quiet = quiet
        self.tty = sys.stdout.isatty()
        self._t0 = time.monotonic()
        self._tenth = -1

    def add(self, rows: Sequence[dict[str, Any]]) -> None:
        self.done += 1
        for r in rows:
            if r.get("passed") is True:
                self.passed[r["controller"]] += 1
        self.show()

    def text(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        elapsed = time.monotonic() - self._t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        eta_text = f"{eta:4.0f} s" if eta == eta else "   ? s"
        passed = " ".join(f"{k} {v}" for k, v in self.passed.items())
        bar = "#" * int(frac * 24)
        return f"  [{bar:<24}] {self.done}/{self.total} cases  passed: {passed}  ETA {eta_text}"

    def show(self) -> None:
        if self.quiet:
            return
        if self.tty:
            print("\r" + self.text(), end="", flush=True)
        else:
            tenth = int(10 * self.done / self.total) if self.total else 10
            if tenth > self._tenth:
                self._tenth = tenth
                print(self.text(), flush=True)

    def finish(self) -> None:
        if self.tty and not self.quiet:
            print()


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A distributed.Client: to ``scheduler`` if given, else to a new LocalCluster."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise CampaignError(
            "auv-campaign needs Dask: pip install 'auv-depth-autopilot[campaign]' "
            "(or pip install 'dask[distributed]')"
        ) from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from exc
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,  # no dashboard; its HTTP server on loopback, any port
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


@dataclass(frozen=True)
class Outcome:
    """What a campaign run did: where, how many cases, how long, the summary."""

    out_dir: Path
    ran: int
    skipped: int
    wall_s: float
    summary: dict[str, Any]


def definition_digest(campaign: Campaign) -> str:
    """SHA-256 of what decides a case's draw and result (not the case count): resuming
    into a directory written by a different definition would mix two campaigns."""
    what = {
        "vary": campaign.vary,
        "spec": campaign.spec,
        "control": campaign.control,
        "scenario": campaign.scenario,
        "vehicle": campaign.vehicle,
        "tick_hz": campaign.tick_hz,
    }
    text = json.dumps(plain(what), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _meta(campaign: Campaign, mode: str) -> dict[str, Any]:
    return {
        "definition_sha256": definition_digest(campaign),
        "campaign": campaign.source,
        "name": campaign.name,
        "seed": campaign.seed,
        "mode": mode,
        "controllers": list(campaign.controllers),
        "columns": columns(campaign),
    }


def _prepare(campaign: Campaign, out_dir: Path, mode: str, resume: bool) -> set[int]:
    """Check DIR against the campaign; the cases already done (resume) or an error."""
    results = out_dir / "results.csv"
    meta_path = out_dir / "campaign.json"
    meta = _meta(campaign, mode)
    if not results.exists() or not read_rows(results)[1]:
        # a fresh folder, or one a failed start left with a header and no case (the cluster
        # did not come up, the run was stopped at once): nothing to keep, nothing to resume
        out_dir.mkdir(parents=True, exist_ok=True)
        results.unlink(missing_ok=True)
        write_json(meta_path, meta)
        return set()
    if not resume:
        raise CampaignError(
            f"{results} already exists: pass --resume to run only the missing cases, "
            "or choose another --out"
        )
    try:
        old = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CampaignError(f"cannot resume: {meta_path} is missing or unreadable") from exc
    for key in ("seed", "mode", "controllers", "columns", "definition_sha256"):
        if old.get(key) != meta[key]:
            raise CampaignError(
                f"cannot resume into {out_dir}: its {key} is {old.get(key)!r}, "
                f"this campaign's is {meta[key]!r}"
            )
    header, rows = read_rows(results)
    done = complete_cases(rows, campaign.controllers)
    keep = [r for r in rows if int(r["case"]) in done]
    if len(keep) != len(rows):  # rows of a half-written case: rewritten when it reruns
        tmp = results.with_suffix(".csv.tmp")
        tmp.unlink(missing_ok=True)
        table = ResultsTable(tmp, header)
        table.append(keep)
        table.close()
        tmp.replace(results)
    return done


def _crash_rows(campaign: Campaign, index: int, exc: BaseException) -> list[dict[str, Any]]:
    """Rows for a task Dask could not finish (its worker died, or the task was lost)."""
    values = draw(campaign, index)
    error = f"{type(exc).__name__}: {exc}".replace("\n", " | ")
    return [
        {
            "case": index,
            "seed": campaign.seed,
            **values,
            "controller": c,
            "passed": False,
            "worker": "",
            "error": error,
        }
        for c in campaign.controllers
    ]


def run_campaign(
    campaign: Campaign,
    out_dir: Path,
    *,
    mode: str = "inprocess",
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    quiet: bool = False,
    report: bool = True,
) -> Outcome:
    """Run every case not yet in ``out_dir``, then write summary.json and report.md."""
    if mode not in MODES:
        raise CampaignError(f"mode {mode!r} is not one of {', '.join(MODES)}")
    done = _prepare(campaign, out_dir, mode, resume)
    todo = [i for i in range(campaign.cases) if i not in done]
    table = ResultsTable(out_dir / "results.csv", columns(campaign))
    progress = Progress(len(todo), campaign.controllers, quiet)
    t0 = time.monotonic()
    started = False  # a row reached results.csv
    try:
        if todo:
            from distributed import as_completed

            with dask_client(scheduler, workers) as client:
                shared = client.scatter(campaign, broadcast=True)
                tag = uuid.uuid4().hex[:8]  # keys unique per run: a shared cluster caches
                futures = {
                    client.submit(run_case, shared, i, mode, key=f"case-{i}-{tag}"): i for i in todo
                }
                for future in as_completed(futures):
                    index = futures[future]
                    try:
                        rows = future.result()
                    except Exception as exc:  # worker died (KilledWorker), task lost, ...
                        rows = _crash_rows(campaign, index, exc)
                    table.append(rows)
                    started = True
                    progress.add(rows)
                    future.release()
    except BaseException:
        table.close()
        if not started and not done:  # a failed start: leave nothing that blocks the next
            (out_dir / "results.csv").unlink(missing_ok=True)
            (out_dir / "campaign.json").unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                out_dir.rmdir()  # only if empty
        raise
    finally:
        table.close()
        progress.finish()
    wall = time.monotonic() - t0
    _, rows = read_rows(out_dir / "results.csv")
    summary = {
        "campaign": campaign.name,
        "seed": campaign.seed,
        "mode": mode,
        "cases": campaign.cases,
        "controllers": summarize(rows, campaign.controllers),
        "workers": sorted({r["worker"] for r in rows if r["worker"]}),
        "ran_cases": len(todo),
        "wall_s": wall,
    }
    write_json(out_dir / "summary.json", summary)
    if report:
        from auv_lab.campaign import report as campaign_report

        campaign_report.write_report(campaign, out_dir, rows, summary)
    return Outcome(out_dir, len(todo), len(done), wall, summary)
