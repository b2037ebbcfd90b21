"""Running a sweep: each job run into its record (``execute``, in whichever process an engine
gives it), and the records gathered in sweep order into a results folder (``run_sweep``).

A sweep is read from its file by sweep_file.py, stored by records.py and tabled by tables.py;
their public names are importable from here too, as ``beliefbot.behaviors.sweep.NAME``.
"""

from __future__ import annotations

import os
import socket
import statistics
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from .brain import Update
from .hooks import update_record
from .records import RECORD_FORMAT, Record, SweepFolder
from .runs import RunConfig, RunPlan, make_filter, plan, replay, run
from .sweep_file import (FOLDER_FORMAT, RECORD_VERSION, REPORTS, Condition, Job, Sweep, SweepError, builtin_sweep,
                         builtin_sweeps, check_sweep, load_sweep, parse_sweep, replay_plan, replay_settings,
                         robot_url, run_config, run_id, run_settings)
from .tables import fmt_value, markdown_table, runs_csv

__all__ = ["FOLDER_FORMAT", "RECORD_FORMAT", "RECORD_VERSION", "REPORTS", "TIMED_UPDATES", "Attempt", "Condition",
           "Job", "Record", "Sweep", "SweepError", "SweepFolder", "SweepProgress", "builtin_sweep", "builtin_sweeps",
           "check_sweep", "execute", "fmt_value", "load_sweep", "markdown_table", "parse_sweep", "replay_plan",
           "replay_settings", "robot_url", "run_config", "run_id", "run_settings", "run_sweep", "runs_csv",
           "time_filter_updates"]


def _error_text(exc: BaseException) -> str:
    return ": ".join(filter(None, (type(exc).__name__, str(exc))))


@dataclass(frozen=True)
class Attempt:
    """What an engine reports about one attempt at a job: the record's JSON text (None if the
    process running it died) and how it went (wall time, host: for timings.jsonl only)."""

    job: Job
    record: str | None
    timing: dict


#: how many of a run's updates are replayed to time the filter
TIMED_UPDATES = 30


def time_filter_updates(config: RunConfig | RunPlan, updates: Sequence[Update]) -> float | None:
    """Median wall seconds of one predict + correct of the run's grid filter, replayed over the
    run's own odometry deltas and readings (at most TIMED_UPDATES of them) once the run is over,
    so that compiling kernels and loading tables are not in it and the simulation is not either.
    The filter is the run's: its grid, sensor and motion models and the ring of its robot type,
    as ``plan`` resolves them from the config (for a sweep's sim: URL, without opening a robot or
    a simulator). None for a run of another filter or of fewer than two updates; an error
    building or updating the filter propagates."""
    run_config = config.config if isinstance(config, RunPlan) else config
    if len(updates) < 2 or run_config.filter != "grid":
        return None
    p = config if isinstance(config, RunPlan) else plan(config)
    filt = make_filter(p.world, p.config.grid, p.config.sensor, p.config.motion, p.robot_type.geometry)
    filt.correct(updates[0].sonar)
    seconds = []
    for u in updates[1:1 + TIMED_UPDATES]:
        t0 = time.perf_counter()
        filt.predict(u.delta)
        filt.correct(u.sonar)
        seconds.append(time.perf_counter() - t0)
    return statistics.median(seconds)


# one run at a time per process: PyBullet clients and numba's thread pool are not meant for
# several runs at once in one process (a Dask worker with several threads would do that)
_RUN_LOCK = threading.Lock()


def execute(job: Job) -> Attempt:
    """Run one job; a run that fails for a reason of its own becomes a failed record."""
    with _RUN_LOCK:
        started = time.time()
        t0 = time.perf_counter()
        filter_s = filter_error = config = settings = None
        try:
            if "log" in job.fields:
                path, replaying = replay_plan(job.fields, job.seed, Path(job.base_dir))
                settings = replay_settings(replaying, job.fields)
                result = replay(path, replaying)
            else:
                config = plan(job.config())  # the map read once, for the settings, the run and its timing
                settings = run_settings(config, job.fields)
                result = run(config, None if job.log_dir is None else Path(job.log_dir))
            record = Record(job.run_id, job.condition, job.condition_index, job.seed, job.fields, settings, "ok",
                            None, result.summary, tuple(update_record(u) for u in result.updates))
        # any error of the run's own (a bad model file, a simulator failure...) is its result
        except Exception as exc:
            record = Record.failed(job, _error_text(exc), settings)
        wall_s = time.perf_counter() - t0
        if record.status == "ok" and config is not None:
            try:
                filter_s = time_filter_updates(config, result.updates)
            # the record stands whatever happens to its timing, which is only for timings.jsonl:
            # there the error is written beside a null time
            except Exception as exc:
                filter_error = _error_text(exc)
    timing = {"run": job.run_id, "status": record.status, "host": socket.gethostname(), "pid": os.getpid(),
              "started_unix_s": round(started, 3), "wall_s": round(wall_s, 6), "updates": len(record.trace),
              "filter_update_s": filter_s}
    if filter_error is not None:
        timing["filter_update_error"] = filter_error
    return Attempt(job, record.to_json(), timing)


@dataclass
class SweepProgress:
    """Counts a progress display shows."""

    total: int
    done: int = 0
    failed: int = 0
    retried: int = 0


def run_sweep(sweep: Sweep, engine, *, folder: SweepFolder | None = None, retry_failed: bool = False,
              keep_logs: bool = False, progress: Callable[[SweepProgress], None] | None = None,
              session: str | None = None) -> list[Record]:
    """Run what ``folder`` does not hold yet (everything without a folder) on ``engine``; every
    record in sweep order. Each record is written as its run ends; a job whose process died is
    retried by the engine; ``retry_failed`` runs failed records again; ``keep_logs`` has each
    run record its log in the folder's logs/RUN/ (the workers must see the folder)."""
    jobs = sweep.jobs()
    if keep_logs:
        if folder is None:
            raise SweepError("keeping the runs' logs needs a results folder (--out)")
        jobs = [replace(j, log_dir=str((folder.path / "logs" / j.run_id).resolve())) for j in jobs]
    held = folder.records() if folder is not None else {}
    if retry_failed:
        held = {k: r for k, r in held.items() if r.status == "ok"}
    known = {j.run_id for j in jobs}
    held = {k: r for k, r in held.items() if k in known}
    todo = [j for j in jobs if j.run_id not in held]
    state = SweepProgress(total=len(jobs), done=len(held), failed=sum(r.status == "failed" for r in held.values()))
    if progress:
        progress(state)
    records = dict(held)
    for attempt in engine.run(todo):
        entry = {**attempt.timing, **({"session": session} if session else {})}
        if attempt.record is None:
            state.retried += 1
        else:
            record = Record.from_json(attempt.record, attempt.job.run_id)
            records[record.run_id] = record
            if folder is not None:
                folder.write_record(record.run_id, attempt.record)
            state.done += 1
            state.failed += record.status == "failed"
        if folder is not None:
            folder.log_timing(entry)
        if progress:
            progress(state)
    return [records[j.run_id] for j in jobs]
