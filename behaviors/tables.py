"""The project's one table printer: rows of figures as terminal columns, Markdown or HTML, and
a sweep's records as runs.csv.

A table is a sequence of dicts, every one with the first row's keys, which are its columns in
that order. Each cell is ``fmt(key, value)``, a string; ``fmt_value`` is the sweeps' choice
(rates as percentages, floats to 3 significant digits, None as '-'). The commands print
``text_table`` (via ``print_table``); a sweep folder's summary.md holds its ``markdown_table``
and its index.html its ``html_table``. An empty sequence of rows is an empty table, "".
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import fields
from html import escape
from typing import TYPE_CHECKING

from .scoring import RunSummary

if TYPE_CHECKING:
    from .records import Record

#: a cell's text from its column's key and its value
CellFormat = Callable[[str, object], str]


def _cells(rows: Sequence[dict], fmt: CellFormat) -> tuple[list[str], list[list[str]]]:
    """The columns' keys and every row's cells, formatted."""
    keys = list(rows[0])
    return keys, [[fmt(k, r[k]) for k in keys] for r in rows]


def text_table(rows: Sequence[dict], fmt: CellFormat) -> str:
    """Columns under their keys, each padded to its widest cell and two spaces apart; a line
    per row, each ending in a newline."""
    if not rows:
        return ""
    keys, cells = _cells(rows, fmt)
    widths = [max(len(k), *(len(row[i]) for row in cells)) for i, k in enumerate(keys)]
    lines = [keys, *cells]
    return "".join("  ".join(c.ljust(w) for c, w in zip(line, widths)) + "\n" for line in lines)


def print_table(rows: Sequence[dict], fmt: CellFormat) -> None:
    """Print ``text_table(rows, fmt)`` to standard output."""
    print(text_table(rows, fmt), end="")


def markdown_table(rows: Sequence[dict], fmt: CellFormat) -> str:
    """A Markdown (GitHub) table: a header row, its rule, a line per row; newline-terminated."""
    if not rows:
        return ""
    keys, cells = _cells(rows, fmt)
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines) + "\n"


def html_table(rows: Sequence[dict], fmt: CellFormat) -> str:
    """An HTML <table>: a row of <th> keys, a row of <td> cells per row; every text escaped."""
    if not rows:
        return ""
    keys, cells = _cells(rows, fmt)
    return ("<table>\n<tr>" + "".join(f"<th>{escape(str(k))}</th>" for k in keys) + "</tr>\n"
            + "\n".join("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in row) + "</tr>" for row in cells)
            + "\n</table>")


def fmt_value(key: str, value) -> str:
    """A table cell: rates as percentages, floats to 3 significant digits, None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, float) and key in ("converged_by_30", "recovered_within_40"):
        return f"{value:.0%}"
    if isinstance(value, float):
        return f"{value:.3g}" if not math.isnan(value) else "nan"
    return str(value)


def _flat(value) -> str:
    """A CSV cell: a list as its items joined by 'x' (a grid 20x20x20), a table as sorted JSON,
    None as empty."""
    if isinstance(value, list):
        return "x".join(str(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return "" if value is None else str(value)


def runs_csv(records: Iterable[Record]) -> str:
    """One row per run: its id, condition, seed, status, fields, summary and error."""
    records = list(records)
    config_keys = list(dict.fromkeys(k for r in records for k in r.config))
    summary_keys = [f.name for f in fields(RunSummary)]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["run", "condition", "seed", "status", *config_keys, *summary_keys, "error"])
    for r in records:
        s = r.summary.to_dict() if r.summary else {}
        writer.writerow([r.run_id, r.condition, r.seed, r.status, *(_flat(r.config.get(k)) for k in config_keys),
                         *(_flat(s.get(k)) for k in summary_keys), r.error or ""])
    return out.getvalue()
