"""``beliefbot report RUN_DIR``: write a run folder's report.html again from its log and metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from beliefbot.behaviors.report import read_run_dir, write_report
from beliefbot.behaviors.runs import log_world
from beliefbot.maps import BeliefbotError


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="write a run folder's report.html (video, summary, figures, settings)",
                       description="Write RUN_DIR/report.html and its figures again from RUN_DIR's log.jsonl "
                                   "and metrics.json: for runs made before reports, or after a change to them. "
                                   "The page links whatever video the folder holds.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (log.jsonl, metrics.json)")
    p.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    log, metrics = read_run_dir(run_dir)
    try:
        world = log_world(log)
    except BeliefbotError as exc:  # the paths are drawn without walls; the rest of the page stands
        print(f"beliefbot: note: no walls in the paths figure: {exc}")
        world = None
    files = write_report(run_dir, log, metrics, world=world)
    print(f"wrote {files.page} and {len(files.figures)} figures"
          + (f"; the video is {files.video.name}" if files.video else "; no video in the folder"))
    return 0
