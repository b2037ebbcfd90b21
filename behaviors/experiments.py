"""The lab's questions as built-in sweeps, and what a sweep's records say: tables and a report.

The experiments are the sweep files in behaviors/sweeps/ (resolution: grid 10, 20, 30 in the
tutorial world; worlds: tutorial, shannon, empty at 20; sigma: the Gaussian sonar model's
sigma; stationary: a robot that never moves, updated again and again; targets: the tutorial
world at 20 x 20 x 20 over 20 seeds, converged by update 30 and recovered within 40 updates of
a kidnapping), so ``beliefbot experiment NAME`` is ``beliefbot sweep`` of a file with a name.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from beliefbot.maps.files import write_bytes_atomic, write_text_atomic

from .engines import LocalEngine
from .runs import RunConfig
from .records import Record, SweepFolder
from .sweep import SweepProgress, run_sweep
from .sweep_file import Sweep, builtin_sweep, builtin_sweeps, run_config
from .tables import fmt_value, markdown_table, runs_csv

#: "by update 30" and "within 40 updates" of the targets
CONVERGE_BY = 30
RECOVER_WITHIN = 40

EXPERIMENTS = tuple(builtin_sweeps())


def experiment_sweep(name: str, *, seeds: Sequence[int] | None = None, steps: int | None = None) -> Sweep:
    """The built-in sweep ``name``, over ``seeds`` and with ``steps`` per run if given."""
    return builtin_sweep(name).with_overrides(seeds=seeds, steps=steps)


def conditions(name: str, *, steps: int | None = None) -> dict[str, RunConfig]:
    """The runs an experiment compares, by label (seed 0)."""
    sweep = experiment_sweep(name, steps=steps)
    return {c.label: run_config(c.fields, 0, Path(sweep.base_dir)) for c in sweep.conditions}


def experiment(name: str, *, seeds: Sequence[int], steps: int | None = None, workers: int = 2,
               progress: Callable[[SweepProgress], None] | None = None) -> list[Record]:
    """Run a built-in sweep in local processes, nothing stored; its records in sweep order."""
    return run_sweep(experiment_sweep(name, seeds=seeds, steps=steps), LocalEngine(workers), progress=progress)


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def _rate(hits: Sequence[bool]) -> float | None:
    return sum(hits) / len(hits) if hits else None


def converged_in_time(record: Record) -> bool:
    s = record.summary
    return s.converged_update is not None and s.converged_update <= CONVERGE_BY


def recovered_in_time(record: Record) -> bool:
    s = record.summary
    return s.updates_to_recover is not None and s.updates_to_recover <= RECOVER_WITHIN


def by_condition(records: Sequence[Record]) -> dict[str, list[Record]]:
    """The records that ran to the end, by condition label, in sweep order."""
    groups: dict[str, list[Record]] = {r.condition: [] for r in records}
    for r in records:
        if r.status == "ok":
            groups[r.condition].append(r)
    return groups


def table(records: Sequence[Record]) -> list[dict]:
    """One row per condition: how often and how fast it localized, and how well it ended."""
    rows = []
    for label, group in by_condition(records).items():
        s = [r.summary for r in group]
        kidnapped = [r for r in group if r.summary.kidnap_update is not None]
        tail = [[t["mass_near_truth"] for t in r.trace[-10:]] for r in group]
        entropy = [[t["normalized_entropy"] for t in r.trace[-10:]] for r in group]
        finals = [x for x in s if x.final_error_m is not None]
        rows.append({
            "condition": label,
            "runs": len(group),
            "converged_by_30": _rate([converged_in_time(r) for r in group]),
            "median_converged_update": _median(x.converged_update for x in s),
            "recovered_within_40": _rate([recovered_in_time(r) for r in kidnapped]),
            "median_updates_to_recover": _median(r.summary.updates_to_recover for r in kidnapped),
            "final_error_m": statistics.mean(x.final_error_m for x in finals) if finals else None,
            "final_error_deg": math.degrees(statistics.mean(x.final_error_rad for x in finals)) if finals else None,
            "mass_near_truth_last10": float(np.mean([v for t in tail for v in t])) if group else None,
            "entropy_last10": float(np.mean([v for t in entropy for v in t])) if group else None,
            "failed": sum(r.condition == label and r.status == "failed" for r in records),
        })
    return rows


def stationary_trace(records: Sequence[Record]) -> list[dict]:
    """Per update, averaged over the runs that ran to the end: what repeated updates do."""
    ok = [r for r in records if r.status == "ok"]
    n = min((len(r.trace) for r in ok), default=0)
    return [{"update": k,
             "estimate_error_m": float(np.mean([r.trace[k]["estimate_error_m"] for r in ok])),
             "mass_near_truth": float(np.mean([r.trace[k]["mass_near_truth"] for r in ok])),
             "normalized_entropy": float(np.mean([r.trace[k]["normalized_entropy"] for r in ok]))} for k in range(n)]


def report_rows(sweep: Sweep, records: Sequence[Record]) -> list[dict]:
    """The rows a sweep reports: per condition, or per update for a "trace" sweep."""
    return stationary_trace(records) if sweep.report == "trace" else table(records)


def write_report(folder: SweepFolder, sweep: Sweep, records: Sequence[Record], *, plots: bool = True) -> list[Path]:
    """runs.csv, the figures in plots/ (unless ``plots`` is False), summary.md and index.html (the
    same as a page, linking each kept log's report.html); the figures' paths."""
    write_text_atomic(folder.path / "runs.csv", runs_csv(records))
    figures: list[Path] = []
    if plots:
        from .plots import sweep_figures  # matplotlib is imported only when pictures are asked for

        (folder.path / "plots").mkdir(exist_ok=True)
        for name, png in sweep_figures(records, folder.timings(), converge_by=CONVERGE_BY,
                                       recover_within=RECOVER_WITHIN).items():
            figures.append(folder.path / "plots" / f"{name}.png")
            write_bytes_atomic(figures[-1], png)
    write_text_atomic(folder.path / "summary.md", summary_markdown(sweep, records, figures, folder.path))
    from .report import write_sweep_index

    write_sweep_index(folder.path, f"Sweep {sweep.name}", sweep.description or "", report_rows(sweep, records),
                      fmt_value, figures)
    return figures


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def summary_markdown(sweep: Sweep, records: Sequence[Record], figures: Sequence[Path], root: Path) -> str:
    failed = [r for r in records if r.status == "failed"]
    lines = [f"# Sweep {sweep.name}", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    total = len(sweep.conditions) * len(sweep.seeds)
    lines += [f"{len(records)} of {_count(total, 'run')} ({_count(len(sweep.conditions), 'condition')} x "
              f"{_count(len(sweep.seeds), 'seed')}) recorded: {len(records) - len(failed)} ran to the end, "
              f"{len(failed)} failed. One record per run in `runs/`, all of them in `runs.csv`.", ""]
    lines += [markdown_table(report_rows(sweep, records), fmt_value)]
    if sweep.note:
        lines += [sweep.note, ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.relative_to(root).as_posix()})" for p in figures] + [""]
    if failed:
        lines += ["## Failed runs", ""] + [f"- `{r.run_id}` ({r.condition}, seed {r.seed}): {r.error}"
                                            for r in failed] + [""]
    return "\n".join(lines)
