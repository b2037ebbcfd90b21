"""The ``beliefbot`` command: one module per subcommand, each adding its own parser."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from beliefbot.maps.errors import BeliefbotError

# Subcommand modules under beliefbot.tools; each defines add_parser(subparsers).
COMMANDS = ("cmd_maps", "cmd_bench", "cmd_gridworld", "cmd_estimate", "cmd_precompute",
            "cmd_emulate", "cmd_run", "cmd_calibrate",
            "cmd_experiment", "cmd_sweep", "cmd_workbook", "cmd_report", "cmd_import", "cmd_benchdoc")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: what was wrong, and where to read the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="beliefbot", description="A Pioneer robot stack that knows where it is.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"beliefbot.tools.{name}").add_parser(sub)
    return parser


def set_up_process() -> None:
    """What the command sets in its own process (a library import sets nothing).

    GNU OpenMP (numba's threading layer here) spins at the end of a parallel region; when the
    scheduler puts its worker on the same core as the caller, the spin holds the worker off for
    a time slice, and a filter update takes several times as long. Waiting passively costs
    nothing measurable when the threads are on different cores. The OpenMP runtime reads the
    variable when it starts, at the first parallel kernel; a value the user set is kept, and
    child processes (sweep workers) inherit it.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main(argv: list[str] | None = None) -> int:
    set_up_process()
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="beliefbot: %(message)s")
    try:
        return int(args.func(args) or 0)
    except BeliefbotError as exc:
        print(f"beliefbot: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("beliefbot: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`beliefbot ... | head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
