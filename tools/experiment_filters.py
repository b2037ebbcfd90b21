"""``beliefbot experiment filters``: the grid and the particle filter on the same logs, as a table."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from beliefbot.behaviors.filter_study import (CONDITIONS, REALISTIC_RING, load_replays, plot, study, study_worlds,
                                              table)
from beliefbot.maps.files import write_text_atomic


def add_options(parser: argparse.ArgumentParser) -> None:
    """The options only ``experiment filters`` takes."""
    parser.add_argument("--logs", metavar="DIR", default="runs/filters",
                        help="filters: where the recorded runs go (kept and reused; default runs/filters), "
                             "and the table as filters.json")
    parser.add_argument("--plot", metavar="FILE.png", help="filters: also plot tracking error against CPU time")
    parser.add_argument("--worlds", metavar="W,W,...",
                        help="filters: worlds by name or map file (default tutorial, shannon and office if built in)")
    parser.add_argument("--tabulate", action="store_true",
                        help="filters: tabulate (and plot) the replays saved in --logs again, replaying nothing")
    parser.add_argument("--ring", metavar="QUERY", default=REALISTIC_RING,
                        help="filters: the sim: URL query of the sonar ring (default: the realistic ring)")


def run(args: argparse.Namespace) -> int:
    seeds = list(range(args.seeds or 20))
    worlds = args.worlds.split(",") if args.worlds else study_worlds()
    total = len(worlds) * len(seeds) * (1 + len(CONDITIONS))
    if args.tabulate:
        results = load_replays(Path(args.logs))
        worlds = list(dict.fromkeys(r.world for r in results))
    else:
        with tqdm(total=total, desc="experiment filters", unit="job", disable=None, leave=False) as bar:
            results = study(Path(args.logs), worlds=worlds, seeds=seeds, steps=args.steps, ring=args.ring,
                            workers=args.workers, progress=lambda: bar.update(1))
    rows = table(results)
    write_text_atomic(Path(args.logs) / "filters.json", json.dumps(rows, indent=1) + "\n")
    if args.plot:
        plot(rows, Path(args.plot))
    if args.json:
        json.dump(rows, sys.stdout)
        print()
        return 0
    keys = list(rows[0])
    shown = [{k: ("-" if r[k] is None else f"{r[k]:.0%}" if k in ("converged_by_30", "recovered_within_40", "lost_share")
                  else f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k])) for k in keys} for r in rows]
    widths = {k: max(len(k), *(len(r[k]) for r in shown)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in shown:
        print("  ".join(r[k].ljust(widths[k]) for k in keys))
    if not any(Path(w).stem == "office" for w in worlds):
        print("\n(no built-in office world on this branch: tutorial and shannon only)")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
