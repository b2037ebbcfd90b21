"""``experiment filters``: the grid and the particle filter replayed over the same recorded runs.

Logs are recorded once per (world, seed): the simulated Pioneer wanders from a random pose with
the realistic sonar ring and is kidnapped halfway (the filter that ran live does not matter: the
wanderer steers by the sonars alone). Each filter condition is then replayed over every log,
on the brain's schedule (an update every ``update_every`` steps from the first, as
``runs.replay`` does), and scored on its ``estimate()``, the sub-cell mean for the grid as for
the particles:

    converged_by_30     runs within 0.3 m and 30 deg for 3 updates by update 30
    tracking_median_m   median position error over the updates from convergence up to the
                        kidnapping (converged runs): how precise the filter is while it tracks
    tracking_mean_m     the mean over the same updates, which the updates lost in between weigh on
    lost_share          the share of those updates outside 0.3 m and 30 deg: how often it lost track
    recovered_within_40 kidnapped runs localized again within 40 updates
    cpu_ms_per_update   process CPU time of predict + correct + estimate, all threads, mean over
                        the updates after the first (which loads kernels and tables)
    memory_mb           peak of the memory traced while building the filter and running its
                        first update (tables, beliefs, particles), median over the runs (a
                        process's first run of a kind also loads its compiled kernels)
"""

from __future__ import annotations

import json
import math
import statistics
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from beliefbot.localization import MotionModel
from beliefbot.localization.mcl import MclConfig
from beliefbot.localization.sensor import LAB_SENSOR
from beliefbot.maps import BeliefbotError, builtin_worlds
from beliefbot.maps.files import write_text_atomic
from beliefbot.robot import read_log

from .engines import map_jobs
from .experiments import CONVERGE_BY, RECOVER_WITHIN
from .model_study import RINGS
from .runs import DEFAULT_UPDATE_EVERY, ReplaySettings, RunConfig, log_world, make_filter, run
from .scoring import summarize, within

#: the sonar ring of the study: the simulator's realistic preset
REALISTIC_RING = RINGS["realistic"]
#: where a study keeps its replays, beside the logs
REPLAYS_FILE = "replays.json"
#: the grid's cells for the "10 cm" condition, and its heading bins
FINE_CELL_M = 0.1
FINE_HEADINGS = 36


class StudyError(BeliefbotError):
    """A study's saved results that cannot be read."""


@dataclass(frozen=True)
class FilterCondition:
    """One filter to replay: a label, "grid" with a shape (None: cells of FINE_CELL_M), or "mcl"."""

    label: str
    kind: str
    grid: tuple[int, int, int] | None = (20, 20, 20)
    mcl: MclConfig = field(default_factory=MclConfig)

    def grid_for(self, world) -> tuple[int, int, int]:
        if self.grid is not None:
            return self.grid
        return (max(1, round(world.width / FINE_CELL_M)), max(1, round(world.height / FINE_CELL_M)), FINE_HEADINGS)


CONDITIONS = (
    FilterCondition("grid 20^3", "grid"),
    FilterCondition("grid 10 cm", "grid", None),
    FilterCondition("mcl 500", "mcl", mcl=MclConfig(500, 500)),
    FilterCondition("mcl 2000", "mcl", mcl=MclConfig(2000, 2000)),
    FilterCondition("mcl 10000", "mcl", mcl=MclConfig(10_000, 10_000)),
    FilterCondition("mcl kld 500-10000", "mcl", mcl=MclConfig(500, 10_000)),
)


def study_worlds() -> list[str]:
    """tutorial and shannon, and the built-in office world where there is one."""
    return ["tutorial", "shannon"] + (["office"] if "office" in builtin_worlds() else [])


@dataclass(frozen=True)
class Replayed:
    """One condition replayed over one log (small: it crosses process boundaries)."""

    world: str
    seed: int
    label: str
    errors: tuple[tuple[float, float], ...]
    kidnap_update: int | None
    cpu_ms_per_update: float
    memory_mb: float
    mean_particles: float | None


def record(world: str, seed: int, steps: int, out_dir: Path, ring: str = REALISTIC_RING) -> Path:
    """Record one run's log (grid filter live, no video) under out_dir; returns the log's path."""
    robot = f"sim:{world}" + (f"?{ring}" if ring else "")
    run(RunConfig(robot=robot, steps=steps, seed=seed, video=False, progress=False), out_dir)
    return out_dir / "log.jsonl"


def log_settings(log) -> ReplaySettings:
    """The filter settings a log was recorded with (its header's), the defaults where it is silent."""
    return ReplaySettings.from_header(log.header.extra, str(log.path)).over(
        ReplaySettings(update_every=DEFAULT_UPDATE_EVERY, sensor=LAB_SENSOR, motion=MotionModel()))


def kidnap_update(log, updates: int, update_every: int) -> int | None:
    """The first of a replay's ``updates`` (one per ``update_every`` steps) after the log's
    kidnapping; None if it has none."""
    at_step = log.header.extra.get("kidnap_at")
    if not isinstance(at_step, int):
        return None
    # update k happens after step k * update_every + 1, as in runs.replay
    return sum(1 for k in range(updates) if k * update_every + 1 <= at_step)


def replay_condition(log_path: Path, condition: FilterCondition) -> Replayed:
    """Replay ``condition``'s filter over a log, timing each update and tracing the first's memory."""
    log = read_log(log_path)
    world = log_world(log)
    settings = log_settings(log)
    update_every = settings.update_every
    records = log.steps[::update_every]  # the records the brain's updates read
    tracemalloc.start()
    filt = make_filter(world, condition.grid_for(world), settings.sensor, settings.motion, log.header.geometry,
                       kind=condition.kind, mcl=condition.mcl, seed=log.header.seed)
    errors, cpu, counts = [], [], []
    previous = None
    for k, rec in enumerate(records):
        t0 = time.process_time()
        if previous is not None:
            filt.predict(rec.odometry.relative_to(previous))
        filt.correct(rec.sonar)
        estimate = filt.estimate()
        if k == 0:
            memory = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        else:
            cpu.append(time.process_time() - t0)
        previous = rec.odometry
        errors.append((estimate.pose.distance_to(rec.true_pose), estimate.pose.angle_to(rec.true_pose)))
        if condition.kind == "mcl":
            counts.append(filt.n)
    return Replayed(world.name, int(log.header.seed or 0), condition.label, tuple(errors),
                    kidnap_update(log, len(records), update_every),
                    1e3 * statistics.mean(cpu) if cpu else math.nan, memory / 2 ** 20,
                    statistics.mean(counts) if counts else None)


def record_job(job):
    """record(*job), for a pool of processes."""
    return record(*job)


def _replay_job(job):
    return replay_condition(*job)


def study(out_dir: Path, *, worlds: Sequence[str], seeds: Sequence[int], steps: int = 500,
          conditions: Sequence[FilterCondition] = CONDITIONS, ring: str = REALISTIC_RING, workers: int = 2,
          progress: Callable[[], None] | None = None) -> list[Replayed]:
    """Record a log per (world, seed) under out_dir (kept, reused if already there), then replay
    every condition over each. Results in (world, seed, condition) order."""
    folder = {w: Path(w).stem for w in worlds}  # a map file's runs are named by its stem
    logs = [out_dir / f"{folder[w]}-seed{s}" / "log.jsonl" for w in worlds for s in seeds]
    todo = [(w, s, steps, out_dir / f"{folder[w]}-seed{s}", ring) for w in worlds for s in seeds
            if not (out_dir / f"{folder[w]}-seed{s}" / "log.jsonl").exists()]
    each = (lambda _: progress()) if progress else None
    map_jobs(record_job, todo, workers, each)
    results = map_jobs(_replay_job, [(log, c) for log in logs for c in conditions], workers, each)
    write_text_atomic(out_dir / REPLAYS_FILE, json.dumps([asdict(r) for r in results]) + "\n")
    return results


def load_replays(out_dir: Path) -> list[Replayed]:
    """The replays a study saved in out_dir, to tabulate again without replaying."""
    path = out_dir / REPLAYS_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return [Replayed(**{**d, "errors": tuple(tuple(e) for e in d["errors"])}) for d in data]
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the saved replays ({exc.strerror}); run the study first") from None
    except (ValueError, TypeError, KeyError) as exc:
        raise StudyError(f"{path}: not a study's saved replays ({exc})") from None


def table(results: Sequence[Replayed]) -> list[dict]:
    """One row per (world, condition)."""
    rows = []
    keys = list(dict.fromkeys((r.world, r.label) for r in results))
    for world, label in keys:
        group = [r for r in results if r.world == world and r.label == label]
        summaries = [summarize(list(r.errors), kidnap_update=r.kidnap_update) for r in group]
        tracking = []
        for r, s in zip(group, summaries):
            if s.converged_update is None:
                continue
            end = r.kidnap_update if r.kidnap_update is not None else len(r.errors)
            tracking += list(r.errors[s.converged_update:end])
        kidnapped = [s for s in summaries if s.kidnap_update is not None]
        rows.append({
            "world": world, "filter": label, "runs": len(group),
            "converged_by_30": sum(s.converged_update is not None and s.converged_update <= CONVERGE_BY
                                   for s in summaries) / len(summaries),
            "tracking_median_m": statistics.median(e for e, _ in tracking) if tracking else None,
            "tracking_mean_m": statistics.mean(e for e, _ in tracking) if tracking else None,
            "lost_share": (sum(not within(*e) for e in tracking) / len(tracking)) if tracking else None,
            "recovered_within_40": (sum(s.updates_to_recover is not None and s.updates_to_recover <= RECOVER_WITHIN
                                        for s in kidnapped) / len(kidnapped)) if kidnapped else None,
            "final_error_m": statistics.mean(s.final_error_m for s in summaries),
            "cpu_ms_per_update": statistics.mean(r.cpu_ms_per_update for r in group),
            "memory_mb": statistics.median(r.memory_mb for r in group),
            "mean_particles": (statistics.mean(r.mean_particles for r in group)
                               if group[0].mean_particles is not None else None),
        })
    return rows


def plot(rows: Sequence[dict], path: Path) -> None:
    """Median tracking error against CPU time per update, a point per (world, filter), as a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from matplotlib.ticker import FormatStrFormatter

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    worlds = list(dict.fromkeys(r["world"] for r in rows))
    markers = dict(zip(worlds, "osD^v"))
    labels = list(dict.fromkeys(r["filter"] for r in rows))
    colors = dict(zip(labels, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for r in rows:
        if r["tracking_median_m"] is None:
            continue
        ax.scatter(r["cpu_ms_per_update"], r["tracking_median_m"], marker=markers[r["world"]],
                   color=colors[r["filter"]], s=40)
    handles = [Patch(color=colors[label], label=label) for label in labels]
    handles += [ax.scatter([], [], color="grey", marker=markers[w], label=w) for w in worlds]
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.set_xlabel("CPU time per update [ms] (log scale)")
    ax.set_ylabel("median tracking error [m] (log scale)")
    ax.set_title("grid and particle filters on the same logs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(handles=handles, fontsize=8, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)

