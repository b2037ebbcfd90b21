"""``beliefbot bench NAME [--json]``: run a benchmark and print its named figures."""

from __future__ import annotations

import argparse
import importlib
import json

from beliefbot.maps.errors import BeliefbotError

from .args import parse_grid, positive_int

# Benchmark name -> "module:function" under beliefbot.tools; each function takes the parsed
# arguments and returns a dict of named figures (numbers or short strings).
BENCHMARKS: dict[str, str] = {
    "maps": "bench_maps:run",
    "estimator": "bench_estimator:run",
    "ranges": "bench_ranges:run",
    "sim": "bench_sim:run",
    "p2os": "bench_p2os:run",
    "filter": "bench_filter:run",
    "mcl": "bench_mcl:run",
    "video": "bench_video:run",
    "live": "bench_live:run",
}


class BenchError(BeliefbotError):
    pass


def add_parser(sub) -> None:
    parser = sub.add_parser("bench", help="run a benchmark: " + ", ".join(sorted(BENCHMARKS)))
    parser.add_argument("name", metavar="NAME", help="one of: " + ", ".join(sorted(BENCHMARKS)))
    parser.add_argument("--json", action="store_true", help="print one JSON object of named figures")
    parser.add_argument("--repeat", type=int, default=None, help="repetitions (default: the benchmark's own)")
    parser.add_argument("--map", metavar="PATH|building", help="filter, ranges: measure on this map (building: "
                        "a synthetic 24 x 52 m floor of 66,000 walls)")
    parser.add_argument("--grid", type=parse_grid, metavar="G", help="filter, ranges: the grid on --map "
                        "(default: cells of about 10 cm and 5 degrees)")
    parser.add_argument("--run-steps", type=positive_int, metavar="N", help="filter with --map: steps of the "
                        "whole run measured (default 60)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.name not in BENCHMARKS:
        raise BenchError(f"unknown benchmark '{args.name}'; expected one of: {', '.join(sorted(BENCHMARKS))}")
    module, _, func = BENCHMARKS[args.name].partition(":")
    figures = getattr(importlib.import_module(f"beliefbot.tools.{module}"), func)(args)
    if args.json:
        print(json.dumps(figures))
    else:
        width = max(len(k) for k in figures)
        for key, value in figures.items():
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            print(f"{key:<{width}}  {shown}")
    return 0
