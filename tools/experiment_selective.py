"""``beliefbot experiment selective``: selective updates against full ones on the same logs, as a table."""

from __future__ import annotations

import argparse
import json
import sys

from tqdm import tqdm

from beliefbot.behaviors.model_study import DEFAULT_RING
from beliefbot.behaviors.selective_study import GRID, TV_BOUND, study, table
from beliefbot.behaviors.tables import print_table

from .experiment_filters import study_options


def _fmt(key: str, value) -> str:
    if key.startswith(("selective_share", "tracked_")) and value is not None:
        return f"{value:.0%}"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def run(args: argparse.Namespace) -> int:
    seeds, logs, ring, worlds = study_options(args, 10)
    with tqdm(total=2 * len(worlds) * len(seeds), desc="experiment selective", unit="job", disable=None,
              leave=False) as bar:
        results = study(logs, worlds=worlds, seeds=seeds, steps=args.steps or 500, ring=ring, workers=args.workers,
                        progress=lambda: bar.update(1))
    rows = table(results)
    if args.json:
        json.dump({"rows": rows, "runs": [vars(r) for r in results]}, sys.stdout)
        print()
        return 0
    print(f"sonar ring: {args.ring or DEFAULT_RING}; logs in {logs}; grid: {GRID.label} (36 heading bins); "
          f"{len(seeds)} seeds per world")
    print_table(rows, _fmt)
    over = sum(row["over_001"] for row in rows)
    print(f"\n{over} of {len(results)} runs over the total-variation bound {TV_BOUND}")
    return 0
