"""The lab's questions as tables over seeds, run in parallel over processes.

resolution: grid 10, 20, 30 in the tutorial world; worlds: tutorial, shannon, empty at 20;
sigma: the Gaussian sonar model's sigma; stationary: a robot that never moves, updated again
and again; targets: the issue's acceptance figures (tutorial, 20 x 20 x 20, 20 seeds,
converged by update 30 and recovered within 40 updates of a kidnapping).
"""

from __future__ import annotations

import math
import multiprocessing
import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from beliefbot.localization import GaussianSensor

from .runs import RunConfig, run
from .scoring import RunSummary

#: "by update 30" and "within 40 updates" of the targets
CONVERGE_BY = 30
RECOVER_WITHIN = 40


@dataclass(frozen=True)
class Outcome:
    """What one run of an experiment yields (small, so it crosses process boundaries cheaply)."""

    label: str
    seed: int
    summary: RunSummary
    #: per update: (error_m, error_rad, mass_near_truth, normalized_entropy)
    trace: tuple[tuple[float, float, float, float], ...]


def _one(job: tuple[str, RunConfig]) -> Outcome:
    label, config = job
    result = run(config)
    trace = tuple((u.quality.error_m, u.quality.error_rad, u.quality.mass_near_truth,
                   u.quality.normalized_entropy) for u in result.updates)
    return Outcome(label, config.seed, result.summary, trace)


def run_all(jobs: Sequence[tuple[str, RunConfig]], *, workers: int = 2,
            progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run every (label, config), ``workers`` at a time in fresh processes; results in job order."""
    jobs = [(label, replace(config, video=False, progress=False)) for label, config in jobs]
    if workers <= 1:
        outcomes = []
        for job in jobs:
            outcomes.append(_one(job))
            if progress:
                progress(outcomes[-1])
        return outcomes
    # spawn, not fork: the parent may already run numba and OpenMP threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        outcomes = []
        for outcome in pool.map(_one, jobs):
            outcomes.append(outcome)
            if progress:
                progress(outcome)
        return outcomes


def _jobs(conditions: dict[str, RunConfig], seeds: Sequence[int]) -> list[tuple[str, RunConfig]]:
    return [(label, replace(config, seed=seed)) for label, config in conditions.items() for seed in seeds]


def conditions(name: str, *, steps: int = 500) -> dict[str, RunConfig]:
    """The runs an experiment compares, by label."""
    base = RunConfig(steps=steps)
    if name == "resolution":
        return {f"grid {k}": replace(base, grid=(k, k, k)) for k in (10, 20, 30)}
    if name == "worlds":
        return {w: replace(base, robot=f"sim:{w}") for w in ("tutorial", "shannon", "empty")}
    if name == "sigma":
        return {f"sigma {s:g} m": replace(base, sensor=GaussianSensor(sigma_m=s)) for s in (0.1, 0.25, 0.5, 1.0)}
    if name == "stationary":
        return {"stationary": replace(base, behavior="stay", update_every=1, kidnap_at=None, steps=min(steps, 40))}
    if name == "targets":
        return {"tutorial 20x20x20": base}
    raise KeyError(name)


EXPERIMENTS = ("resolution", "worlds", "sigma", "stationary", "targets")


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def table(outcomes: Sequence[Outcome]) -> list[dict]:
    """One row per condition: how often and how fast it localized, and how well it ended."""
    rows = []
    for label in dict.fromkeys(o.label for o in outcomes):
        group = [o for o in outcomes if o.label == label]
        s = [o.summary for o in group]
        kidnapped = [x for x in s if x.kidnap_update is not None]
        tail = [o.trace[-10:] for o in group]
        rows.append({
            "condition": label,
            "runs": len(group),
            "converged_by_30": sum(x.converged_update is not None and x.converged_update <= CONVERGE_BY
                                   for x in s) / len(s),
            "median_converged_update": _median(x.converged_update for x in s),
            "recovered_within_40": (sum(x.updates_to_recover is not None and x.updates_to_recover <= RECOVER_WITHIN
                                        for x in kidnapped) / len(kidnapped)) if kidnapped else None,
            "median_updates_to_recover": _median(x.updates_to_recover for x in kidnapped),
            "final_error_m": statistics.mean(x.final_error_m for x in s),
            "final_error_deg": math.degrees(statistics.mean(x.final_error_rad for x in s)),
            "mass_near_truth_last10": float(np.mean([[t[2] for t in tr] for tr in tail])),
            "entropy_last10": float(np.mean([[t[3] for t in tr] for tr in tail])),
        })
    return rows


def stationary_trace(outcomes: Sequence[Outcome]) -> list[dict]:
    """Per update, averaged over seeds: what repeated updates of a standing robot do."""
    n = min(len(o.trace) for o in outcomes)
    return [{"update": k,
             "error_m": float(np.mean([o.trace[k][0] for o in outcomes])),
             "mass_near_truth": float(np.mean([o.trace[k][2] for o in outcomes])),
             "normalized_entropy": float(np.mean([o.trace[k][3] for o in outcomes]))} for k in range(n)]


def experiment(name: str, *, seeds: Sequence[int], steps: int = 500, workers: int = 2,
               progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    return run_all(_jobs(conditions(name, steps=steps), seeds), workers=workers, progress=progress)
