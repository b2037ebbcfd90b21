"""``beliefbot benchdoc [--run NAME,...|fast] [--check]``: write the benchmarks page from the stored
bench JSON (see beliefbot.tools.benchdoc)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import benchdoc


def _bench_list(text: str) -> tuple[str, ...]:
    names = benchdoc.FAST if text == "fast" else tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in benchdoc.BENCHES]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"'{text}': expected 'fast' or stored benches separated by commas, from: {', '.join(benchdoc.BENCHES)}")
    return names


def add_parser(sub) -> None:
    p = sub.add_parser(
        "benchdoc", help="write the benchmarks page (docs/benchmarks.md) from the stored bench JSON",
        description="Make the benchmarks page from the `beliefbot bench ... --json` outputs stored under "
                    "the bench folder (one NAME.json each, with the machine and the date). --run reruns "
                    "benches first, each in a fresh process, and stores their output.")
    p.add_argument("page", nargs="?", default="docs/benchmarks.md", metavar="PAGE",
                   help="the page (default docs/benchmarks.md)")
    p.add_argument("--bench-dir", default="docs/bench", metavar="DIR",
                   help="the stored bench JSON (default docs/bench)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--run", type=_bench_list, metavar="NAME,...|fast",
                      help="rerun these benches first ('fast': " + ", ".join(benchdoc.FAST) + "; the building's, "
                           + ", ".join(benchdoc.SLOW) + ", take minutes and memory, so only when named)")
    mode.add_argument("--check", action="store_true",
                      help="write nothing; exit 1 if the page is not what the stored JSON makes")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    page, folder = Path(args.page), Path(args.bench_dir)
    if not folder.is_dir():
        raise benchdoc.BenchDocError(f"{folder}: no such folder of stored benches")
    if args.check:
        if benchdoc.stale(page, folder):
            print(f"{page}: stale; regenerate with `{benchdoc.REGENERATE}`")
            return 1
        print(f"{page}: up to date")
        return 0
    for name in args.run or ():
        print(f"running beliefbot bench {' '.join(benchdoc.BENCHES[name])}", file=sys.stderr)
        benchdoc.capture(name, folder)
    text = benchdoc.regenerate(page, folder)
    print(f"{page}: {text.count(chr(10))} lines from {len(benchdoc.load(folder))} stored benches")
    return 0
