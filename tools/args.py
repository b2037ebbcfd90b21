"""Argument parsers shared by subcommands."""

from __future__ import annotations

import argparse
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
