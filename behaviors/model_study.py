"""The sensor model chosen from data: simulated logs replayed through each model, and the targets.

Simulating is the costly, machine-dependent part, so it is done once: ``record_logs`` writes
the runs of a scenario (a world, its grid, steps and kidnapping) on a given sonar ring, and
everything else is computed from logs alone. ``replay_models`` re-runs the filter over each
log with each sensor model (the truth in a simulated log scores it), ``models_table`` and
``targets_table`` turn the outcomes into rows. The same logs give the same tables on any
machine.

Logs recorded elsewhere (an import's, with its own map and no truth of ours) are scored beside
them, on the grid ``default_shape`` gives their map, and every model is replayed through the
grid filter and the particle filter alike.

A model "calibrated from other logs" is cross-calibrated: the logs are split in two by seed
parity, and each half is replayed through the RangeBeamSensor fitted (on true poses) to the
other half, so no log is ever scored by a model that has seen it.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from beliefbot.localization import BeamSensor, GaussianSensor, SensorModel
from beliefbot.localization.calibration import fit_range_beam
from beliefbot.localization.grid import default_shape
from beliefbot.localization.sensor import LAB_SENSOR, sensor_model_from_spec
from beliefbot.maps import Pose, load_map
from beliefbot.robot import read_log

from .calibrate import reading_pairs
from .engines import map_jobs
from .runs import ReplaySettings, RunConfig, RunError, default_sensor, log_world, replay, run
from .scoring import RECOVER_WITHIN, RunSummary, within

#: sonar rings by name, as sim: URL query strings: the simulator's presets (sim/sonar.py).
#: "realistic" is the simulator's default (a Polaroid lobe, specular smooth walls, multipath,
#: dropouts); "gentle" the earlier ring (a 15 degree cone of 5 rays, 2 cm noise, every wall
#: echoing at any angle).
RINGS = {
    "realistic": "sonar=realistic",
    "gentle": "sonar=gentle",
}
DEFAULT_RING = "realistic"
#: the label of the cross-calibrated model in the tables
CALIBRATED = "calibrated (other logs)"
#: the label of the default model (runs.default_sensor for each log's world and grid); in a
#: dict of models, this string stands for it
DEFAULT = "default"


@dataclass(frozen=True)
class Scenario:
    """One world's targets: the runs to record and what they must achieve.

    converge_by: the update by which a run must have converged (the estimate within 0.3 m and
    30 degrees for 3 updates); min_converged: the share of runs that must; tracked_min: the share
    of tracking updates (after converging, outside the RECOVER_WITHIN updates after a
    kidnapping) within the tolerance; min_recovered: the share of kidnapped runs recovered within
    RECOVER_WITHIN updates (None: no kidnapping); median_error_m / _deg: the largest median
    tracking error of the estimate (None: no such target).
    """

    world: str
    grid: tuple[int, int, int]
    steps: int
    kidnap_at: int | None
    converge_by: int
    min_converged: float
    tracked_min: float
    min_recovered: float | None
    median_error_m: float | None
    median_error_deg: float | None


def scenarios() -> dict[str, Scenario]:
    """The targets' scenarios by world: tutorial and shannon at 20^3, 500 steps, kidnapped at 250;
    the office at 10 cm and 5 degrees, 800 steps, no kidnapping."""
    room = dict(grid=(20, 20, 20), steps=500, kidnap_at=250, converge_by=30, min_converged=1.0,
                tracked_min=0.97, min_recovered=19 / 20, median_error_m=0.10, median_error_deg=5.0)
    return {"tutorial": Scenario("tutorial", **room), "shannon": Scenario("shannon", **room),
            "office": Scenario("office", default_shape(load_map("office")), 800, None, converge_by=100, min_converged=16 / 20,
                               tracked_min=0.95, min_recovered=None, median_error_m=None, median_error_deg=None)}


def imported_scenario(world: str, grid: tuple[int, int, int]) -> Scenario:
    """How a log recorded elsewhere is scored: on ``grid``, converged by update 100 as in the
    office, no kidnapping and no targets of its own."""
    return Scenario(world, grid, 0, None, converge_by=100, min_converged=0.0, tracked_min=0.0,
                    min_recovered=None, median_error_m=None, median_error_deg=None)


#: the grid imported logs are scored on: cells of 20 cm and 10 degrees, which keeps a building's
#: replays through five models to minutes (a run there would choose 10 cm and 5 degrees)
IMPORTED_CELL_M = 0.2
IMPORTED_HEADING_BINS = 36


def imported(logs: Sequence[str | Path]) -> dict[str, Scenario]:
    """The scenarios of logs recorded elsewhere, by the world their headers name, on a grid of
    IMPORTED_CELL_M and IMPORTED_HEADING_BINS."""
    out = {}
    for path in logs:
        log = read_log(path)
        shape = default_shape(log_world(log), cell_m=IMPORTED_CELL_M, ntheta=IMPORTED_HEADING_BINS)
        out[log.header.map_name] = imported_scenario(log.header.map_name, shape)
    return out


def log_path(folder: str | Path, world: str, seed: int) -> Path:
    return Path(folder) / f"{world}-seed{seed}" / "log.jsonl"


def record_logs(folder: str | Path, scenario: Scenario, seeds: Sequence[int], *, ring: str = DEFAULT_RING,
                progress: Callable[[Path], None] | None = None) -> list[Path]:
    """Simulate the scenario's runs on ``ring`` (a RINGS name or a sim: query string) into
    folder/WORLD-seedS/log.jsonl; logs already there are kept. Returns the log paths.

    The robot's path does not depend on the filter (the wanderer reads the sonars only), so the
    runs are recorded with a coarse grid and every model is scored by replaying them."""
    query = RINGS.get(ring, ring)
    paths = []
    for seed in seeds:
        path = log_path(folder, scenario.world, seed)
        if not path.exists():
            config = RunConfig(robot=f"sim:{scenario.world}" + (f"?{query}" if query else ""),
                               grid=(10, 10, 8), steps=scenario.steps, seed=seed, kidnap_at=scenario.kidnap_at,
                               video=False, progress=False)
            run(config, path.parent)
        paths.append(path)
        if progress:
            progress(path)
    return paths


@dataclass(frozen=True)
class LogOutcome:
    """One log replayed through one model."""

    world: str
    seed: int
    model: str
    summary: RunSummary
    #: the filter replayed: "grid" or "mcl"
    filter: str = "grid"


def _world_and_seed(path: Path, header=None) -> tuple[str, int]:
    """The world a log was recorded in and its seed (0 if it records none); ``header``: the
    log's header, if already read."""
    header = header or read_log(path).header
    return header.map_name, int(header.seed or 0)


def calibrate_on(logs: Sequence[Path], grids: dict[str, tuple[int, int, int]]) -> SensorModel:
    """The RangeBeamSensor fitted on the true poses of ``logs``, each world's readings paired
    with the nominal ranges of its grid's cells (behaviors.calibrate)."""
    by_world: dict[str, list[Path]] = {}
    for path in logs:
        by_world.setdefault(_world_and_seed(path)[0], []).append(path)
    parts = [reading_pairs(paths, grid=grids[world]) for world, paths in by_world.items()]
    expected = np.concatenate([p.expected for p in parts])
    observed = np.concatenate([p.observed for p in parts])
    return fit_range_beam(expected, observed, parts[0].max_range, bearings_rad=parts[0].bearings_rad).model


def cross_calibrated(logs: Sequence[Path], grids: dict[str, tuple[int, int, int]]) -> dict[Path, SensorModel]:
    """For each log, the model ``calibrate_on`` fits to the logs of the other seed parity, as a
    dict from log path to its model."""
    halves: dict[int, list[Path]] = {0: [], 1: []}
    for path in logs:
        halves[_world_and_seed(path)[1] % 2].append(path)
    if not (halves[0] and halves[1]):
        raise RunError("cross-calibration needs logs of both even and odd seeds")
    fitted = {parity: calibrate_on(halves[1 - parity], grids) for parity in (0, 1)}
    return {path: fitted[_world_and_seed(path)[1] % 2] for path in logs}


#: the seeds the shipped model is calibrated on: none of the seeds the tables score (0..19)
CALIBRATION_SEEDS = range(100, 110)


def calibrate_shipped(folder: str | Path, scenario_of: dict[str, Scenario], *, ring: str = DEFAULT_RING,
                      seeds: Sequence[int] = CALIBRATION_SEEDS) -> SensorModel:
    """The model to ship as ``calibrated``: recorded on ``ring`` in every scenario's world with
    ``seeds``, fitted by ``calibrate_on`` on each world's grid."""
    logs = [p for sc in scenario_of.values() for p in record_logs(folder, sc, seeds, ring=ring)]
    return calibrate_on(logs, {w: sc.grid for w, sc in scenario_of.items()})


#: the Gaussian of ``experiment models``: the beam mixture's hit sigma, without the mixture
GAUSS_SIGMA_M = 0.15


def default_models() -> dict[str, SensorModel | str | None]:
    """The models ``experiment models`` compares: the lab's Gaussian, a Gaussian of the beam's
    hit sigma (GAUSS_SIGMA_M), the textbook beam mixture, the shipped ``calibrated`` model (fitted
    on seeds none of the tables score) and the default (DEFAULT)."""
    return {"lab": LAB_SENSOR, "gauss": GaussianSensor(sigma_m=GAUSS_SIGMA_M), "beam": BeamSensor(),
            "calibrated": sensor_model_from_spec("calibrated"), DEFAULT: DEFAULT}


def replay_models(logs: Sequence[str | Path], models: dict[str, SensorModel | str | None],
                  grids: dict[str, tuple[int, int, int]], *, filters: Sequence[str] = ("grid",),
                  particle_seeds: int = 1, workers: int = 1,
                  progress: Callable[[LogOutcome], None] | None = None) -> list[LogOutcome]:
    """Replay every log through every model (None: cross-calibrated from the other logs; DEFAULT:
    runs.default_sensor for the log's world and grid) and every filter, on the grid ``grids``
    gives its world. A log that records no seed (an import's) is replayed through the particle
    filter ``particle_seeds`` times, with its seeds 0, 1, ... (the outcomes' seeds), since one
    recording is then the only data and one particle filter's run is one draw. ``workers`` > 1
    replays in that many processes (the outcomes are the same). Outcomes in (filter, model, log)
    order."""
    logs = [Path(p) for p in logs]
    calibrated = cross_calibrated(logs, grids) if any(m is None for m in models.values()) else {}
    headers = {path: read_log(path).header for path in logs}
    jobs = []
    for kind in filters:
        for label, model in models.items():
            for path in logs:
                header = headers[path]
                world, seed = _world_and_seed(path, header)
                if model is None:
                    chosen = calibrated[path]
                elif isinstance(model, str):
                    chosen = default_sensor(header.geometry)
                else:
                    chosen = model
                settings = ReplaySettings(grid=grids[world], sensor=chosen, filter=kind)
                draws = range(particle_seeds) if kind == "mcl" and header.seed is None else [None]
                jobs += [(path, settings, draw, LogOutcome(world, seed if draw is None else draw, label, None, kind))
                         for draw in draws]
    return map_jobs(_replayed, jobs, workers, progress)


def _replayed(job) -> LogOutcome:
    """A replay_models job: (log, settings, particle seed or None, its outcome without a summary)."""
    path, settings, draw, outcome = job
    return replace(outcome, summary=replay(path, settings, seed=draw).summary)


def _share(flags: list[bool]) -> float | None:
    return sum(flags) / len(flags) if flags else None


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def models_table(outcomes: Sequence[LogOutcome], scenario_of: dict[str, Scenario]) -> list[dict]:
    """One row per (world, model): convergence, tracking, recovery and mean log evidence.

    converged: share of runs converged by the scenario's update; tracked: the share of all runs'
    tracking updates within 0.3 m and 30 deg, and worst_tracked that of the worst run; tracking error:
    the median over runs of each run's median estimate error; recovered: share of kidnapped runs
    recovered within RECOVER_WITHIN updates; log evidence: the mean over runs of the mean per
    update (natural log)."""
    rows = []
    for world, kind, label in dict.fromkeys((o.world, o.filter, o.model) for o in outcomes):
        s = [o.summary for o in outcomes if o.world == world and o.model == label and o.filter == kind]
        by = scenario_of[world].converge_by
        tracked = [x.tracked_fraction for x in s if x.tracked_fraction is not None]
        counted = sum(x.tracked_updates for x in s)
        kidnapped = [x for x in s if x.kidnap_update is not None]
        rows.append({
            "world": world, "filter": kind, "model": label, "runs": len(s),
            "converged_by": by,
            "converged": _share([x.converged_update is not None and x.converged_update <= by for x in s]),
            "median_converged_update": _median(x.converged_update for x in s),
            "tracked": sum(x.tracked_fraction * x.tracked_updates for x in s if x.tracked_updates) / counted
            if counted else None,
            "worst_tracked": min(tracked) if tracked else None,
            "tracking_error_m": _median(x.median_tracking_error_m for x in s),
            "tracking_error_deg": _median(None if x.median_tracking_error_rad is None
                                          else math.degrees(x.median_tracking_error_rad) for x in s),
            "recovered": _share([x.updates_to_recover is not None and x.updates_to_recover <= RECOVER_WITHIN
                                 for x in kidnapped]),
            "mean_log_evidence": statistics.fmean(x.mean_log_evidence for x in s),
        })
    return rows


def targets_table(rows: Sequence[dict], scenario_of: dict[str, Scenario]) -> list[dict]:
    """The targets against the ``models_table`` rows: one row per (world, model, target)
    with the figure, the target and whether it is met. The tracked share is that of all the
    runs' tracking updates together ("at least 97% of updates")."""
    out = []
    for row in rows:
        sc = scenario_of[row["world"]]
        checks = [("converged by update %d" % sc.converge_by, row["converged"], sc.min_converged, ">="),
                  ("tracking updates within 0.3 m, 30 deg", row["tracked"], sc.tracked_min, ">=")]
        if sc.min_recovered is not None:
            checks.append((f"recovered within {RECOVER_WITHIN} updates", row["recovered"], sc.min_recovered, ">="))
        if sc.median_error_m is not None:
            checks.append(("median tracking error [m]", row["tracking_error_m"], sc.median_error_m, "<="))
            checks.append(("median tracking error [deg]", row["tracking_error_deg"], sc.median_error_deg, "<="))
        for name, value, target, sense in checks:
            met = value is not None and (value >= target - 1e-12 if sense == ">=" else value <= target + 1e-12)
            out.append({"world": row["world"], "model": row["model"], "target": name, "value": value,
                        "wanted": f"{sense} {target:.3g}", "met": met})
    return out


def study_scenarios(worlds: Sequence[str], *, steps: int | None = None) -> dict[str, Scenario]:
    """The scenarios of ``worlds``, with ``steps`` (and the kidnapping halfway) if given."""
    all_ = scenarios()
    chosen = {w: all_[w] for w in worlds}
    if steps is not None:
        chosen = {w: replace(sc, steps=steps, kidnap_at=None if sc.kidnap_at is None else steps // 2)
                  for w, sc in chosen.items()}
    return chosen


def twin_pose_report(folder: str | Path, seeds: Sequence[int], *, ring: str = DEFAULT_RING,
                     sensor: SensorModel | None = None) -> str:
    """The empty room's symmetry: a half turn about its centre maps it onto itself, so its
    belief splits between the true pose and that twin. Records the room's runs (as the rooms'
    scenario: 20^3, 500 steps, kidnapped at 250) and says how many end with the estimate at
    the truth, how many at the twin, how many elsewhere (within 0.3 m and 30 degrees)."""
    room = replace(scenarios()["tutorial"], world="empty")
    world = load_map("empty")
    xmin, ymin, xmax, ymax = world.bounds
    truth = twin = other = 0
    for path in record_logs(folder, room, seeds, ring=ring):
        last = replay(path, ReplaySettings(grid=room.grid, sensor=sensor or default_sensor())).updates[-1]
        t, e = last.true_pose, last.estimate.pose
        mirrored = Pose(xmin + xmax - t.x, ymin + ymax - t.y, t.theta + math.pi)
        if within(e.distance_to(t), e.angle_to(t)):
            truth += 1
        elif within(e.distance_to(mirrored), e.angle_to(mirrored)):
            twin += 1
        else:
            other += 1
    return (f"the final estimate is at the true pose in {truth}, at its twin (the half turn about the "
            f"room's centre) in {twin}, elsewhere in {other}")


#: how far the default may fall behind a rival: a point of tracked share, a tenth of median error
TRACKED_MARGIN = 0.01
ERROR_MARGIN = 0.10


def default_checks(rows: Sequence[dict], rivals: dict[str, Sequence[str]]) -> list[dict]:
    """The default model against its rivals in each (world, filter) of ``models_table`` rows:
    rivals maps a rival's label to the worlds it is judged in. One row per comparison: the
    default's and the rival's tracked share and median error [m], and whether the default is
    within TRACKED_MARGIN of the rival's tracked share and ERROR_MARGIN of its median error
    ("met"), and whether it is no worse at all ("strict"). A figure that is None (no tracking
    updates) on the default's side fails, on the rival's side passes."""
    by = {(r["world"], r["filter"], r["model"]): r for r in rows}
    out = []
    for (world, kind, label), row in by.items():
        if label != DEFAULT:
            continue
        for rival, worlds in rivals.items():
            other = by.get((world, kind, rival))
            if other is None or world not in worlds:
                continue
            t, rt = row["tracked"], other["tracked"]
            e, re = row["tracking_error_m"], other["tracking_error_m"]

            def ok(margin_t: float, margin_e: float) -> bool:
                tracked_ok = rt is None or (t is not None and t >= rt - margin_t - 1e-12)
                error_ok = re is None or (e is not None and e <= re * (1 + margin_e) + 1e-12)
                return tracked_ok and error_ok
            out.append({"world": world, "filter": kind, "against": rival, "tracked": t, "rival_tracked": rt,
                        "error_m": e, "rival_error_m": re, "met": ok(TRACKED_MARGIN, ERROR_MARGIN),
                        "strict": ok(0.0, 0.0)})
    return out
