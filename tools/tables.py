"""Column-aligned text tables for the commands that print rows of figures."""

from __future__ import annotations

from collections.abc import Callable, Sequence


def print_table(rows: Sequence[dict], fmt: Callable[[str, object], str]) -> None:
    """Print ``rows`` (dicts with the first row's keys) as columns under their keys, each cell
    ``fmt(key, value)``, padded to its column's width."""
    keys = list(rows[0])
    shown = [{k: fmt(k, r[k]) for k in keys} for r in rows]
    widths = {k: max(len(k), *(len(r[k]) for r in shown)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in shown:
        print("  ".join(r[k].ljust(widths[k]) for k in keys))
