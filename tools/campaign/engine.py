"""``freeflyer campaign``: the runs of a campaign on Dask distributed, their results as they come.

The runs go to an embedded ``LocalCluster`` (``--workers W`` processes of one
thread, scheduler and workers on 127.0.0.1, no dashboard) or to a running
cluster (``--scheduler tcp://HOST:PORT``); each run is one task
(:func:`tools.campaign.run.execute`). Dask reschedules the tasks of a worker
that dies. A run that raises or passes its time limit is recorded as failed
with its error and submitted once more (a run ok on its retry keeps the first
attempt's error in its row); the campaign goes on.

The client writes everything, as each result arrives, each file atomically
(written beside and renamed): ``runs/<run>.json`` (the row, typed) and
``runs.csv`` (every row so far), so a campaign stopped at any point (Ctrl-C,
SIGKILL, the machine) keeps every finished run. ``--resume`` runs only the
missing ones (and the owed retry of a run that failed once); the inputs are a
function of the campaign file and the run index alone (:mod:`tools.campaign.spec`),
so they are the same runs with the same results. ``campaign.json`` holds the
campaign and scenario texts: resuming with other files is refused.
``inputs/<run>.yaml`` is each run's parameter file (``freeflyer launch`` runs
it on the graph). At the end ``report.md`` and its figures (:mod:`tools.campaign.report`).

Exit code 0 when every run is ok, 1 when some failed, 2 on bad input (the
campaign file, the output directory, the scheduler), 130 on Ctrl-C.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import signal
import sys
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Iterator, TextIO

from sim_bridge.config import ConfigError
from tools.analysis.metrics import RunSummary
from tools.campaign.spec import Campaign, RunInputs, load_campaign, run_inputs

#: runs.csv's first columns; the run's dispersed inputs follow
RESULT_COLUMNS = (("run", "status", "error", "attempts")
                  + tuple(f.name for f in fields(RunSummary))
                  + ("setup_s", "wall_s", "analysis_s", "total_s"))
ATTEMPTS = 2             # a failed run is submitted once more
CONNECT_TIMEOUT = 30.0   # [s] to reach a --scheduler


class CampaignError(Exception):
    """Bad input to the campaign (one-line message)."""


@dataclass(frozen=True)
class CampaignOptions:
    campaign: Path
    out: Path
    runs: int | None = None           # None: the file's
    workers: int = 2                  # LocalCluster processes
    scheduler: str | None = None      # tcp://HOST:PORT of a running cluster
    keep_bags: bool = False
    resume: bool = False


# =================================================================== results
def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class Results:
    """The rows of a campaign in ``out``: ``runs/<run>.json`` and ``runs.csv``."""

    def __init__(self, out: Path, input_columns: list[str]):
        self.out = out
        self.columns = list(RESULT_COLUMNS) + input_columns
        (out / "runs").mkdir(parents=True, exist_ok=True)
        self.rows: dict[int, dict] = {}
        for path in sorted((out / "runs").glob("*.json")):
            row = json.loads(path.read_text())
            self.rows[row["run"]] = row

    def done(self, run: int) -> bool:
        """Whether ``run`` needs no more attempt (ok, or failed on its last attempt)."""
        row = self.rows.get(run)
        return row is not None and (row["status"] == "ok" or row["attempts"] >= ATTEMPTS)

    def put(self, row: dict) -> None:
        self.rows[row["run"]] = row
        _write_atomic(self.out / "runs" / f"{row['run']:04d}.json", json.dumps(row, indent=1))
        self.write_csv()

    def write_csv(self) -> None:
        lines = _CsvText()
        w = csv.DictWriter(lines, self.columns, extrasaction="ignore")
        w.writeheader()
        for run in sorted(self.rows):
            w.writerow({k: "" if v is None else v for k, v in self.rows[run].items()})
        _write_atomic(self.out / "runs.csv", "".join(lines.parts))

    def count(self, status: str) -> int:
        return sum(1 for row in self.rows.values() if row["status"] == status)


class _CsvText:
    """A write() target for csv (the file itself is written atomically at once)."""

    def __init__(self):
        self.parts: list[str] = []

    def write(self, s: str) -> None:
        self.parts.append(s)


def _row(inputs: RunInputs, attempt: int, result: dict | None, error: str = "") -> dict:
    row = {"run": inputs.run, "status": "failed" if result is None else "ok", "error": error,
           "attempts": attempt}
    row.update(result or {})
    row.update(inputs.values)
    return row


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"[:300]


# ================================================================== progress
class Progress:
    """Runs done and failed, runs per minute (this session), ETA: in place on a terminal,
    a line per result otherwise."""

    def __init__(self, total: int, results: Results, stream: TextIO = sys.stderr):
        self.total, self.results, self.stream = total, results, stream
        self.tty = stream.isatty()
        self.t0 = time.monotonic()
        self.done_before = sum(results.done(r) for r in range(total))

    def line(self) -> str:
        done = sum(self.results.done(r) for r in range(self.total))
        failed = sum(1 for r in range(self.total) if self.results.done(r)
                     and self.results.rows[r]["status"] == "failed")
        minutes = (time.monotonic() - self.t0) / 60.0
        rate = (done - self.done_before) / minutes if minutes > 0 else 0.0
        eta = f"{(self.total - done) / rate:.1f} min" if rate > 0 else "-"
        return (f"[campaign] {done}/{self.total} runs done, {failed} failed, "
                f"{rate:.1f} runs/min, ETA {eta}")

    def show(self) -> None:
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


# ===================================================================== dask
@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator:
    """A Client of the cluster at ``scheduler``, or of a LocalCluster on 127.0.0.1."""
    from distributed import Client, LocalCluster
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except OSError as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with client:
            yield client
        return
    with _workers_ignore_ctrl_c():
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", protocol="tcp", dashboard_address=None,
                               silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client


@contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Processes started inside ignore SIGINT (a terminal's Ctrl-C reaches the whole process
    group): the client alone stops the campaign and closes the cluster."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _prepare(opts: CampaignOptions, c: Campaign) -> None:
    """The output directory: new, or (``--resume``) made by the same campaign files."""
    manifest = {"campaign": c.source.read_text(), "scenario": c.scenario_path.read_text()}
    path = opts.out / "campaign.json"
    if path.exists():
        if not opts.resume:
            raise CampaignError(f"{opts.out}: holds a campaign already (--resume continues it, "
                                f"or choose another --out)")
        if json.loads(path.read_text()) != manifest:
            raise CampaignError(f"{opts.out}: made from other campaign or scenario files than "
                                f"{c.source} (see {path}); --resume needs the same")
    elif opts.out.exists() and any(opts.out.iterdir()):
        raise CampaignError(f"{opts.out}: exists and is not a campaign directory")
    (opts.out / "inputs").mkdir(parents=True, exist_ok=True)
    _write_atomic(path, json.dumps(manifest, indent=1))


def run_campaign(opts: CampaignOptions, stream: TextIO = sys.stderr) -> int:
    """Run (or resume) a campaign; the exit code (module docstring)."""
    c = load_campaign(opts.campaign)
    total = opts.runs if opts.runs is not None else c.runs
    _prepare(opts, c)
    inputs = {run: run_inputs(c, run) for run in range(total)}
    for run, inp in inputs.items():
        inp.write(opts.out / "inputs" / f"{run:04d}.yaml")
    results = Results(opts.out, list(inputs[0].values))
    keep = str((opts.out / "bags").resolve()) if opts.keep_bags else None
    if keep:
        Path(keep).mkdir(exist_ok=True)
    progress = Progress(total, results, stream)
    todo = [run for run in range(total) if not results.done(run)]
    where = (f"scheduler {opts.scheduler}" if opts.scheduler
             else f"{opts.workers} local workers")
    stream.write(f"[campaign] {c.name}: {total} runs, {total - len(todo)} done before, "
                 f"{where}\n")
    try:
        if todo:
            with dask_client(opts.scheduler, opts.workers) as client:
                _run_all(client, c, todo, inputs, results, keep, progress)
    except KeyboardInterrupt:
        progress.close()
        stream.write(f"[campaign] stopped: {len(results.rows)} runs recorded in {opts.out}; "
                     f"rerun with --resume for the rest\n")
        return 130
    progress.close()
    from tools.campaign.report import write_report
    report = write_report(c, [results.rows[r] for r in range(total)], opts.out)
    failed = results.count("failed")
    stream.write(f"[campaign] wrote {opts.out / 'runs.csv'} and {report}"
                 + (f"; {failed} runs failed" if failed else "") + "\n")
    return 1 if failed else 0


def _run_all(client, c: Campaign, todo: list[int], inputs: dict[int, RunInputs],
             results: Results, keep: str | None, progress: Progress) -> None:
    """Submit the runs, record each result as it arrives, resubmit a failure once."""
    from distributed import as_completed
    from tools.campaign.run import execute

    session = uuid.uuid4().hex[:8]       # keys of their own on a shared scheduler

    def submit(run: int, attempt: int):
        future = client.submit(execute, inputs[run], c.time_limit, keep, pure=False,
                               key=f"{c.name}-{session}-run-{run:04d}-attempt-{attempt}")
        attempts[future.key] = (run, attempt)
        return future

    attempts: dict[str, tuple[int, int]] = {}
    first = {run: results.rows[run]["attempts"] + 1 if run in results.rows else 1
             for run in todo}
    queue = as_completed([submit(run, first[run]) for run in todo])
    for future in queue:
        run, attempt = attempts.pop(future.key)
        try:
            earlier = results.rows.get(run, {}).get("error", "") if attempt > 1 else ""
            row = _row(inputs[run], attempt, future.result(), earlier)
        except Exception as exc:      # the run's own error, or Dask's (KilledWorker ...)
            row = _row(inputs[run], attempt, None, _one_line(exc))
            if attempt < ATTEMPTS:
                queue.add(submit(run, attempt + 1))
        future.release()
        results.put(row)
        progress.show()


def main(args) -> int:
    """The ``freeflyer campaign`` subcommand (argparse namespace from tools/cli.py)."""
    opts = CampaignOptions(Path(args.campaign), Path(args.out), args.runs, args.workers,
                           args.scheduler, args.keep_bags, args.resume)
    if opts.runs is not None and opts.runs < 1 or opts.workers < 1:
        print("freeflyer campaign: --runs and --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        return run_campaign(opts)
    except (CampaignError, ConfigError) as exc:
        print(f"freeflyer campaign: {exc}", file=sys.stderr)
        return 2
