"""Argument parsers shared by subcommands."""

from __future__ import annotations

import argparse
import math
import re

_GRID = re.compile(r"\s*(\d+)\s*(?:x\s*(\d+)\s*x\s*(\d+)\s*)?", re.IGNORECASE)


def parse_grid(text: str) -> tuple[int, int, int]:
    """A pose-grid size: "K" for K x K x K, or "NXxNYxNT" (e.g. "100x100x72") -> (nx, ny, nt).

    Raises argparse.ArgumentTypeError with a one-line message, so it serves as an argparse
    ``type=``.
    """
    match = _GRID.fullmatch(text)
    sizes = match and tuple(int(g) for g in match.groups(match.group(1)))
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(
            f"grid '{text}': expected K (a K x K x K grid) or NXxNYxNT, positive integers, "
            "e.g. 20 or 100x100x72")
    return sizes


def checked(convert, accept, expected: str):
    """An argparse ``type=``: ``convert`` the text, keep it if ``accept(value)``, else a one-line
    error "'TEXT': expected EXPECTED"."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not accept(value):
            raise argparse.ArgumentTypeError(f"'{text}': expected {expected}")
        return value

    return parse


positive_int = checked(int, lambda v: v >= 1, "a positive integer")
seed = checked(int, lambda v: v >= 0, "a seed, an integer >= 0")
positive_float = checked(float, lambda v: math.isfinite(v) and v > 0, "a positive number")
probability = checked(float, lambda v: 0.0 <= v <= 1.0, "a probability in [0, 1]")
seconds = checked(float, lambda v: math.isfinite(v) and v >= 0.0, "a number of seconds >= 0")
tcp_port = checked(int, lambda v: 0 <= v <= 65535, "a TCP port, 0 to 65535")
