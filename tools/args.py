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


def positive_int(text: str) -> int:
    """An integer >= 1, as an argparse ``type=``."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"'{text}': expected a positive integer")
    return value


def seed(text: str) -> int:
    """A random seed: an integer >= 0, as an argparse ``type=``."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"'{text}': expected a seed, an integer >= 0")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0, as an argparse ``type=``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"'{text}': expected a positive number")
    return value


def probability(text: str) -> float:
    """A number in [0, 1], as an argparse ``type=``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"'{text}': expected a probability in [0, 1]")
    return value


def seconds(text: str) -> float:
    """A finite number of seconds >= 0, as an argparse ``type=``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"'{text}': expected a number of seconds >= 0")
    return value


def tcp_port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535, as an argparse ``type=``."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"'{text}': expected a TCP port, 0 to 65535")
    return value
