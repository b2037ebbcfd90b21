"""``beliefbot experiment resolution|worlds|sigma|stationary|targets``: the lab's questions as tables."""

from __future__ import annotations

import argparse
import json
import math
import sys

from tqdm import tqdm

from beliefbot.behaviors.experiments import (CONVERGE_BY, EXPERIMENTS, RECOVER_WITHIN, conditions, experiment,
                                             stationary_trace, table)

from . import cmd_model_study, experiment_filters
from .args import positive_int


def add_parser(sub) -> None:
    names = tuple(dict.fromkeys(EXPERIMENTS + cmd_model_study.NAMES + ("filters",)))
    p = sub.add_parser("experiment", help="the lab's questions as tables over seeds: " + ", ".join(names))
    p.add_argument("name", choices=names, metavar="NAME",
                   help=", ".join(names) + " (filters: grid against particles on the same logs)")
    p.add_argument("--seeds", type=positive_int, default=None, metavar="N",
                   help="seeds 0..N-1 per condition (default 20 for targets, 10 otherwise)")
    p.add_argument("--steps", type=positive_int, default=500, help="steps per run (default 500; stationary: 40)")
    p.add_argument("--workers", type=positive_int, default=2, help="processes in parallel (default 2)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    cmd_model_study.add_arguments(p)
    experiment_filters.add_options(p)
    p.set_defaults(func=_run)


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if not math.isnan(value) else "nan"
    return str(value)


def _print_table(rows: list[dict]) -> None:
    keys = list(rows[0])
    shown = [{k: (f"{r[k]:.0%}" if k in ("converged_by_30", "recovered_within_40") and r[k] is not None
                  else _fmt(r[k])) for k in keys} for r in rows]
    widths = {k: max(len(k), *(len(r[k]) for r in shown)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in shown:
        print("  ".join(r[k].ljust(widths[k]) for k in keys))


def _run(args: argparse.Namespace) -> int:
    if args.name in cmd_model_study.NAMES:
        return cmd_model_study.run(args)
    if args.name == "filters":
        return experiment_filters.run(args)
    seeds = list(range(args.seeds or (20 if args.name == "targets" else 10)))
    total = len(conditions(args.name, steps=args.steps)) * len(seeds)
    with tqdm(total=total, desc=f"experiment {args.name}", unit="run", disable=None, leave=False) as bar:
        outcomes = experiment(args.name, seeds=seeds, steps=args.steps, workers=args.workers,
                              progress=lambda _: bar.update(1))
    rows = stationary_trace(outcomes) if args.name == "stationary" else table(outcomes)
    if args.json:
        json.dump(rows, sys.stdout)
        print()
        return 0
    _print_table(rows)
    if args.name == "targets":
        row = rows[0]
        print(f"\nconverged (within 0.3 m and 30 deg for 3 updates) by update {CONVERGE_BY}: "
              f"{row['converged_by_30']:.0%} of {row['runs']} runs (target 95%)")
        if row["recovered_within_40"] is not None:
            print(f"recovered from the kidnapping within {RECOVER_WITHIN} updates: "
                  f"{row['recovered_within_40']:.0%} (target 90%)")
    if args.name == "worlds":
        print("\nThe empty room looks the same after a half turn about its centre: its belief splits "
              "between twin poses, so about half its runs end with headings off by ~180 deg.")
    if args.name == "stationary":
        print("\nA robot that never moves sees nearly the same reading every update; treating them as "
              "independent makes the belief ever sharper (entropy falls), though nothing new is learnt.")
    return 0
