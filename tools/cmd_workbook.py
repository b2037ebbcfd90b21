"""``beliefbot workbook [FILE] [--fast | --check]``: rerun the lab workbook's commands and rewrite
their outputs (see beliefbot.tools.workbook)."""

from __future__ import annotations

import argparse
import difflib
import sys
from pathlib import Path

from . import workbook


def add_parser(sub) -> None:
    p = sub.add_parser(
        "workbook", help="rerun every command of the lab workbook (docs/lab.md) and rewrite its outputs",
        description="Run each ```sh fast/slow``` and ```python fast/slow``` block of the workbook in its "
                    "project folder and write what it prints into the ```text``` block after it. The slow "
                    "tier (simulated runs and experiments) takes minutes; its runs go under "
                    f"{workbook.RUNS_DIR}/, emptied first.")
    p.add_argument("file", nargs="?", default="docs/lab.md", metavar="FILE",
                   help="the workbook (default docs/lab.md)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--fast", action="store_true", help="rerun only the fast tier (seconds)")
    mode.add_argument("--check", action="store_true",
                      help="write nothing: rerun the fast tier in a scratch copy and check the slow "
                           "tier's form; exit 1 if anything is stale")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise workbook.WorkbookError(f"{path}: no such workbook")
    if args.check:
        return _check(path)
    tiers = ("fast",) if args.fast else workbook.TIERS

    def progress(block: workbook.Block, seconds: float) -> None:
        if block.tier == "slow":
            print(f"  line {block.start + 1}: {block.source.splitlines()[0][:70]} ({seconds:.0f} s)",
                  file=sys.stderr)

    report = workbook.regenerate(path, tiers=tiers, progress=progress)
    done = "; ".join(f"{report.blocks[t]} {t} blocks in {report.seconds[t]:.1f} s" for t in tiers)
    print(f"{path}: {done}")
    return 0


def _check(path: Path) -> int:
    from .cli import build_parser
    parser = build_parser()
    problems = workbook.format_problems(path, parser_check=parser.parse_args)
    for block, now in workbook.stale_blocks(path):
        diff = difflib.unified_diff((block.text or "").splitlines(), now.splitlines(), "committed", "now",
                                    lineterm="", n=1)
        problems.append(f"line {block.start + 1}: output is stale:\n" + "\n".join(list(diff)[:20]))
    for problem in problems:
        print(f"{path}: {problem}")
    if problems:
        print(f"{path}: stale; regenerate with `{workbook.REGENERATE}` (`{workbook.REGENERATE} --fast` "
              "for the fast tier only)")
        return 1
    print(f"{path}: up to date")
    return 0
