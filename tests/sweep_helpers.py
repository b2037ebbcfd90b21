"""What the sweep tests share: a small sweep file and a way to load one from text."""

from __future__ import annotations

from pathlib import Path

from beliefbot.behaviors.sweep_file import Sweep, load_sweep


#: two short runs on a small grid: what every engine test runs
TWO_RUNS = """
name = "two"
seeds = 2
[base]
world = "tutorial"
grid = 8
steps = 16
update_every = 2
"""


def sweep_of(text: str, tmp_path: Path, name: str = "s.toml") -> Sweep:
    """The sweep of file ``name`` in ``tmp_path`` holding ``text``."""
    path = tmp_path / name
    path.write_text(text)
    return load_sweep(path)
