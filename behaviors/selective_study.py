"""``experiment selective``: selective updates against full ones, side by side on the same logs.

Selective updates (localization/filter.py, after Fox, Burgard and Thrun 1999) are an
approximation: once all but 1e-6 of the belief sits in a window, the rest of the map is held
as one floor value. This study measures what that costs and saves on recorded runs (the
filter study's logs: the realistic ring by default, kidnapped halfway). Each log is replayed,
on the brain's schedule, through two filters over the same grid (cells of 10 cm and 36
heading bins, as the filter study's "grid 10 cm"), one with selective updates forced off and
one with them on, and after every update the two beliefs are compared:

    selective_share   the share of updates done selectively (the rest: the filter was not
                      concentrated enough, fell back, or took its one full update in four)
    worst_tv          the largest total variation between the two beliefs over the run,
                      1/2 sum |b_full - b_selective| (held to TV_BOUND: 0.01)
    over_001          runs whose worst_tv is over 0.01
    apart_m           the largest distance between the two filters' estimates over the run
    cpu_ratio         the selective filter's process CPU time over the full one's, all updates
    tracked_full, tracked_selective
                      each filter's share of tracked updates within 0.3 m and 30 deg of the
                      truth (behaviors.scoring), over the runs that converged
    recovered_full, recovered_selective
                      runs whose kidnapped robot each filter found again within 40 updates
    error_full_m, error_selective_m
                      each filter's median tracking error over the runs' tracked updates

The last three pairs say what the approximation costs against the truth, which the total
variation alone does not: two filters can differ by much while a look-alike place grows in
one a few updates before the other, and both be as right or as wrong.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from beliefbot.localization import GridFilter, PoseGrid
from beliefbot.localization.ranges import expected_range_bins
from beliefbot.maps.files import write_text_atomic
from beliefbot.robot import read_log

from .engines import map_jobs
from .filter_study import REALISTIC_RING, FilterCondition, kidnap_update, log_settings, record_job
from .runs import log_world
from .scoring import RECOVER_WITHIN, summarize, tracking_updates

#: the grid both filters run on: the filter study's 10 cm condition
GRID = FilterCondition("grid 10 cm", "grid", None)
#: the bound selective updates are held to
TV_BOUND = 0.01
#: the study's results, beside its logs
RESULTS_FILE = "selective.json"


@dataclass(frozen=True)
class SelectiveReplay:
    """One log replayed through a full and a selective filter."""

    world: str
    seed: int
    updates: int
    selective_updates: int
    worst_tv: float
    worst_tv_update: int
    apart_m: float
    cpu_full_s: float
    cpu_selective_s: float
    tracked_full: float | None = None
    tracked_selective: float | None = None
    recovered_full: bool | None = None
    recovered_selective: bool | None = None
    tracking_errors_full: tuple[float, ...] = ()
    tracking_errors_selective: tuple[float, ...] = ()


def replay_pair(log_path: Path) -> SelectiveReplay:
    """Replay one log through a full and a selective filter on GRID's grid, comparing them after
    every update."""
    log = read_log(log_path)
    world = log_world(log)
    settings = log_settings(log)
    grid = PoseGrid(world, *GRID.grid_for(world), geometry=log.header.geometry)
    bins = expected_range_bins(world, grid, grid.geometry, progress=False)
    filters = {flag: GridFilter(grid, bins, motion=settings.motion, sensor=settings.sensor, selective=flag)
               for flag in (False, True)}
    cpu = {False: 0.0, True: 0.0}
    errors = {False: [], True: []}
    worst, worst_at, apart = 0.0, 0, 0.0
    previous = None
    records = log.steps[::settings.update_every]
    for k, rec in enumerate(records):
        for flag, filt in filters.items():
            t0 = time.process_time()
            if previous is not None:
                filt.predict(rec.odometry.relative_to(previous))
            filt.correct(rec.sonar)
            cpu[flag] += time.process_time() - t0
        previous = rec.odometry
        tv = 0.5 * float(np.abs(filters[False].belief - filters[True].belief).sum())
        if tv > worst:
            worst, worst_at = tv, k
        poses = {flag: filt.estimate().pose for flag, filt in filters.items()}
        apart = max(apart, poses[False].distance_to(poses[True]))
        for flag, pose in poses.items():
            errors[flag].append((pose.distance_to(rec.true_pose), pose.angle_to(rec.true_pose)))
    kidnap = kidnap_update(log, len(records), settings.update_every)
    full, sel = (_against_truth(errors[flag], kidnap) for flag in (False, True))
    return SelectiveReplay(world.name, int(log.header.seed or 0), len(records), filters[True].selective_updates,
                           worst, worst_at, apart, cpu[False], cpu[True],
                           full[0], sel[0], full[1], sel[1], full[2], sel[2])


def _against_truth(errors: list[tuple[float, float]], kidnap: int | None) -> tuple:
    """(share of tracked updates within tolerance, kidnapped robot found again within
    RECOVER_WITHIN updates, the tracked updates' position errors) of one filter's replay."""
    s = summarize(errors, kidnap_update=kidnap)
    tracked = [errors[i][0] for i in tracking_updates(s.updates, s.converged_update, kidnap)]
    found = None if kidnap is None else s.updates_to_recover is not None and s.updates_to_recover <= RECOVER_WITHIN
    return s.tracked_fraction, found, tuple(tracked)


def study(out_dir: Path, *, worlds: Sequence[str], seeds: Sequence[int], steps: int = 500,
          ring: str = REALISTIC_RING, workers: int = 2,
          progress: Callable[[], None] | None = None) -> list[SelectiveReplay]:
    """Record a log per (world, seed) under out_dir (kept, reused if there), then replay each
    through both filters. Results in (world, seed) order, also written to RESULTS_FILE."""
    folder = {w: Path(w).stem for w in worlds}
    runs = [(w, s, out_dir / f"{folder[w]}-seed{s}") for w in worlds for s in seeds]
    each = (lambda _: progress()) if progress else None
    map_jobs(record_job, [(w, s, steps, d, ring) for w, s, d in runs if not (d / "log.jsonl").exists()],
             workers, each)
    results = map_jobs(replay_pair, [d / "log.jsonl" for _, _, d in runs], workers, each)
    write_text_atomic(out_dir / RESULTS_FILE, json.dumps([asdict(r) for r in results]) + "\n")
    return results


def _truth_columns(rs: Sequence[SelectiveReplay]) -> dict:
    """Both filters' figures against the truth over a world's runs (the docstring's last three pairs)."""
    out = {}
    for which in ("full", "selective"):
        tracked = [t for t in (getattr(r, f"tracked_{which}") for r in rs) if t is not None]
        out[f"tracked_{which}"] = statistics.mean(tracked) if tracked else None
    for which in ("full", "selective"):
        found = [f for f in (getattr(r, f"recovered_{which}") for r in rs) if f is not None]
        out[f"recovered_{which}"] = sum(found) if found else None
    for which in ("full", "selective"):
        errors = [e for r in rs for e in getattr(r, f"tracking_errors_{which}")]
        out[f"error_{which}_m"] = statistics.median(errors) if errors else None
    return out


def table(results: Sequence[SelectiveReplay]) -> list[dict]:
    """One row per world: the figures of the module's docstring over its runs."""
    rows = []
    for world in dict.fromkeys(r.world for r in results):
        rs = [r for r in results if r.world == world]
        shares = [r.selective_updates / r.updates for r in rs]
        rows.append({
            "world": world, "runs": len(rs),
            "selective_share": statistics.median(shares),
            "selective_share_min": min(shares), "selective_share_max": max(shares),
            "worst_tv": max(r.worst_tv for r in rs),
            "median_worst_tv": statistics.median(r.worst_tv for r in rs),
            "over_001": sum(r.worst_tv > TV_BOUND for r in rs),
            "apart_m": max(r.apart_m for r in rs),
            "cpu_ratio": sum(r.cpu_selective_s for r in rs) / sum(r.cpu_full_s for r in rs),
            **_truth_columns(rs),
        })
    return rows
