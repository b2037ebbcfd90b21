"""``beliefbot experiment NAME``: a built-in sweep (behaviors/sweeps/NAME.toml) and its table."""

from __future__ import annotations

import argparse
import sys

from beliefbot.behaviors.experiments import EXPERIMENTS, experiment_sweep

from . import cmd_model_study, experiment_filters, experiment_selective
from .cmd_sweep import add_sweep_options, print_outcome, run_and_report

#: the studies computed from recorded logs (not sweeps): sensor models, the targets, the
#: shipped calibration, the grid against the particle filter, selective against full updates
LOG_STUDIES = cmd_model_study.NAMES + ("filters", "selective")


def add_parser(sub) -> None:
    names = EXPERIMENTS + LOG_STUDIES
    p = sub.add_parser("experiment", help="the lab's questions as built-in sweeps, and studies on recorded logs: "
                       + ", ".join(names))
    p.add_argument("name", choices=names, metavar="NAME",
                   help=", ".join(names) + " (filters: grid against particles on the same logs; selective: "
                        "selective against full grid updates)")
    add_sweep_options(p, seeds_help="seeds 0..N-1 per condition (default 20 for targets and filters, 10 otherwise; "
                      "models: an --imported log is replayed through the particle filter with each)",
                      steps_help="steps per run (default 500; stationary: 40; office in targets: 800)")
    cmd_model_study.add_arguments(p)
    experiment_filters.add_options(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.name in LOG_STUDIES and (args.scheduler or args.dask_local):
        print(f"beliefbot: experiment {args.name} replays logs in local processes: expected --workers N, not "
              f"{'--scheduler' if args.scheduler else '--dask-local'} (that runs the sweeps)", file=sys.stderr)
        return 2
    if args.name in cmd_model_study.NAMES:
        return cmd_model_study.run(args)
    if args.name == "filters":
        return experiment_filters.run(args)
    if args.name == "selective":
        return experiment_selective.run(args)
    sweep = experiment_sweep(args.name)
    rows, records = run_and_report(sweep, args)
    print_outcome(rows, records, args)
    if args.json:
        return 0
    if sweep.note:
        print(f"\n{sweep.note}")
    return 0
