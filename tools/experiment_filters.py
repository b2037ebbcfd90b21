"""``beliefbot experiment filters``: the grid and the particle filter on the same logs, as a table."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from beliefbot.behaviors.filter_study import CONDITIONS, load_replays, plot, study, study_worlds, table
from beliefbot.behaviors.model_study import DEFAULT_RING, RINGS
from beliefbot.behaviors.tables import print_table
from beliefbot.maps.files import write_text_atomic


def add_options(parser: argparse.ArgumentParser) -> None:
    """The options only ``experiment filters`` takes (--ring, --logs and --worlds are shared
    with ``experiment models``: see cmd_model_study.add_arguments)."""
    parser.add_argument("--plot", metavar="FILE.png", help="filters: also plot tracking error against CPU time")
    parser.add_argument("--tabulate", action="store_true",
                        help="filters: tabulate (and plot) the replays saved in --logs again, replaying nothing")


def _fmt(key: str, value) -> str:
    if value is None:
        return "-"
    if key in ("converged_by_30", "recovered_within_40", "lost_share"):
        return f"{value:.0%}"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def study_options(args: argparse.Namespace, seeds: int) -> tuple[list[int], Path, str, list[str]]:
    """The seeds (0..N-1, default ``seeds``), logs folder, sim ring query and worlds of a study
    over the filter study's logs (``experiment filters`` and ``selective``)."""
    return (list(range(args.seeds or seeds)), Path(args.logs or "runs/filters"),
            RINGS.get(args.ring or DEFAULT_RING, args.ring), args.worlds.split(",") if args.worlds else study_worlds())


def run(args: argparse.Namespace) -> int:
    seeds, logs, ring, worlds = study_options(args, 20)
    total = len(worlds) * len(seeds) * (1 + len(CONDITIONS))
    if args.tabulate:
        results = load_replays(logs)
        worlds = list(dict.fromkeys(r.world for r in results))
    else:
        with tqdm(total=total, desc="experiment filters", unit="job", disable=None, leave=False) as bar:
            results = study(logs, worlds=worlds, seeds=seeds, steps=args.steps, ring=ring,
                            workers=args.workers, progress=lambda: bar.update(1))
    rows = table(results)
    write_text_atomic(logs / "filters.json", json.dumps(rows, indent=1) + "\n")
    if args.plot:
        plot(rows, Path(args.plot))
    if args.json:
        json.dump(rows, sys.stdout)
        print()
        return 0
    print_table(rows, _fmt)
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
