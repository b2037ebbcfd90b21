"""``beliefbot experiment NAME``: a built-in sweep (behaviors/sweeps/NAME.toml) and its table."""

from __future__ import annotations

import argparse

from beliefbot.behaviors.experiments import CONVERGE_BY, EXPERIMENTS, RECOVER_WITHIN, experiment_sweep

from .cmd_sweep import add_sweep_options, print_outcome, run_and_report


def add_parser(sub) -> None:
    p = sub.add_parser("experiment", help="the lab's questions as built-in sweeps: " + ", ".join(EXPERIMENTS))
    p.add_argument("name", choices=EXPERIMENTS, metavar="NAME", help=", ".join(EXPERIMENTS))
    add_sweep_options(p, seeds_help="seeds 0..N-1 per condition (default 20 for targets, 10 otherwise)",
                      steps_help="steps per run (default 500; stationary: 40)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    sweep = experiment_sweep(args.name)
    rows, records = run_and_report(sweep, args)
    print_outcome(rows, records, args)
    if args.json:
        return 0
    if args.name == "targets" and rows:
        row = rows[0]
        print(f"\nconverged (within 0.3 m and 30 deg for 3 updates) by update {CONVERGE_BY}: "
              f"{row['converged_by_30']:.0%} of {row['runs']} runs (target 95%)")
        if row["recovered_within_40"] is not None:
            print(f"recovered from the kidnapping within {RECOVER_WITHIN} updates: "
                  f"{row['recovered_within_40']:.0%} (target 90%)")
    if sweep.note:
        print(f"\n{sweep.note}")
    return 0
