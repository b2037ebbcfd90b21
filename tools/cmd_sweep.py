"""``beliefbot sweep FILE.toml``: runs crossed over conditions and seeds, on local processes or Dask.

The sweep file's schema is in beliefbot.behaviors.sweep_file's docstring (and the README).
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import re
import sys
import uuid

from tqdm import tqdm

from beliefbot.behaviors.engines import DaskEngine, LocalEngine
from beliefbot.behaviors.experiments import report_rows, write_report
from beliefbot.behaviors.records import Record, SweepFolder
from beliefbot.behaviors.sweep import run_sweep
from beliefbot.behaviors.sweep_file import Sweep, SweepError, check_sweep, load_sweep
from beliefbot.behaviors.tables import fmt_value, print_table

from .args import positive_int


log = logging.getLogger(__name__)

_ADDRESS = re.compile(r"[a-z]+://[^\s/]+:(\d+)")


def scheduler_address(text: str) -> str:
    """An argparse ``type=``: a Dask scheduler's address, PROTOCOL://HOST:PORT."""
    match = _ADDRESS.fullmatch(text)
    if not match or not 0 < int(match.group(1)) <= 65535:
        raise argparse.ArgumentTypeError(f"'{text}': expected a scheduler address, tcp://HOST:PORT")
    return text


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="runs crossed over worlds, grids, models... and seeds, stored and resumable")
    p.add_argument("file", metavar="FILE.toml", help="the sweep file (see the README for its keys)")
    add_sweep_options(p, seeds_help="seeds 0..N-1 instead of the file's", steps_help="steps per run instead of "
                      "the file's")
    p.set_defaults(func=_run)


def add_sweep_options(p: argparse.ArgumentParser, *, seeds_help: str, steps_help: str) -> None:
    """The options ``sweep`` and ``experiment`` share: seeds, steps, the results folder, the engine."""
    p.add_argument("--seeds", type=positive_int, default=None, metavar="N", help=seeds_help)
    p.add_argument("--steps", type=positive_int, default=None, metavar="N", help=steps_help)
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write a record per run, runs.csv, summary.md and plots/ here; run only what is missing")
    p.add_argument("--restart", action="store_true", help="with --out: discard what the folder holds and start over")
    p.add_argument("--retry-failed", action="store_true", help="with --out: run failed runs again")
    p.add_argument("--no-plots", action="store_true", help="with --out: no figures")
    p.add_argument("--keep-logs", action="store_true",
                   help="with --out: keep each run's log.jsonl and metrics.json in DIR/logs/RUN/")
    engines = p.add_mutually_exclusive_group()
    engines.add_argument("--workers", type=positive_int, default=2, metavar="N",
                         help="local processes in parallel (default 2)")
    engines.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                         help="run on the Dask cluster of this scheduler (pip install beliefbot[cluster])")
    engines.add_argument("--dask-local", type=positive_int, default=None, metavar="N",
                         help="run on a Dask LocalCluster of N processes (pip install beliefbot[cluster])")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def run_and_report(sweep: Sweep, args: argparse.Namespace) -> tuple[list[dict], list[Record]]:
    """Check ``sweep``, run it on the engine the options name (into --out if given) with a progress
    bar, write the folder's tables and figures; the report's rows and every record."""
    if (args.restart or args.retry_failed or args.no_plots or args.keep_logs) and args.out is None:
        raise SweepError("--restart, --retry-failed, --no-plots and --keep-logs go with --out DIR")
    sweep = sweep.with_overrides(seeds=None if args.seeds is None else range(args.seeds), steps=args.steps)
    if args.scheduler is not None or args.dask_local is not None:
        engine = DaskEngine(scheduler=args.scheduler, local_workers=args.dask_local)
    else:
        engine = LocalEngine(args.workers)
    check_sweep(sweep)
    folder = None
    if args.out is not None:
        folder = SweepFolder(args.out)
        folder.open(sweep, restart=args.restart)
    log.info("sweep %s: %d runs (%d condition%s x %d seed%s) on %s", sweep.name, len(sweep.jobs()),
             len(sweep.conditions), "" if len(sweep.conditions) == 1 else "s", len(sweep.seeds),
             "" if len(sweep.seeds) == 1 else "s", engine.describe())
    session = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ-") + uuid.uuid4().hex[:6]
    bars: list[tqdm] = []

    def show(state) -> None:
        if not bars:  # made at the first report, so that runs already done do not count in the rate
            bars.append(tqdm(total=state.total, initial=state.done, desc=f"sweep {sweep.name}", unit="run",
                             disable=None, leave=False))
        bar = bars[0]
        bar.set_postfix(failed=state.failed, retried=state.retried, refresh=False)
        bar.update(state.done - bar.n)

    try:
        with engine:
            records = run_sweep(sweep, engine, folder=folder, retry_failed=args.retry_failed,
                                keep_logs=args.keep_logs, progress=show, session=session)
    except KeyboardInterrupt:
        if folder is not None:  # what is done so far, tabled (the figures wait for the whole sweep)
            held = folder.records()
            write_report(folder, sweep, [held[j.run_id] for j in sweep.jobs() if j.run_id in held], plots=False)
        raise
    finally:
        for bar in bars:
            bar.close()
    if folder is not None:
        write_report(folder, sweep, records, plots=not args.no_plots)
    return report_rows(sweep, records), records


def print_rows(rows: list[dict]) -> None:
    if not rows:
        print("no run ran to the end")
        return
    print_table(rows, fmt_value)


def print_outcome(rows: list[dict], records: list[Record], args: argparse.Namespace) -> None:
    if args.json:
        json.dump(rows, sys.stdout)
        print()
        return
    print_rows(rows)
    failed = [r for r in records if r.status == "failed"]
    for r in failed[:5]:
        print(f"failed: {r.run_id} ({r.condition}, seed {r.seed}): {r.error}")
    if len(failed) > 5:
        print(f"... and {len(failed) - 5} more failed runs (see summary.md)")
    if args.out is not None:
        print(f"\n{len(records)} records, runs.csv and summary.md in {args.out}")


def _run(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.file)
    rows, records = run_and_report(sweep, args)
    print_outcome(rows, records, args)
    if sweep.note and not args.json:
        print(f"\n{sweep.note}")
    return 0
