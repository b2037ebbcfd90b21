"""Sonar calibration from recorded runs: pair each reading with the nominal ranges where it was taken.

Simulated runs know their true poses, so every step counts. Real runs do not: the filter is
replayed over the log, updating at every step, and the readings taken where its belief was
confident (most of its mass within 0.25 m and 15 degrees of its best pose) are paired with the
cell the belief would hold most likely without that very reading: each sonar's reading with
the mode of the posterior with that sonar's own factor taken out (prior times the other
sonars' factors). Paired with the posterior's own mode instead, a short reading pulls the
pose to the neighbouring cell that explains it as a hit (on the realistic ring that cell is
the true pose's only a third of the time), and the fit finds half the short readings and a
fraction of the bias.

With ``grid`` given, the nominal ranges are those of the grid cell the pose falls in (its
centre), which is what the filter compares a reading with: the model then learns the sonar as
the filter on that grid sees it, the spread of the nominal range across a cell included. A true
pose and a confident cell then give the same pairs whenever the filter has the right cell,
which is why a calibration from a real robot's logs can come near one from the truth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beliefbot.localization import PoseGrid, SensorModel
from beliefbot.localization.calibration import fit_range_beam
from beliefbot.localization.estimate import neighbourhood
from beliefbot.localization.metrics import quality
from beliefbot.localization.ranges import expected_range_bins, ranges_at_poses
from beliefbot.localization.sensor import RangeBeamSensor, quantize_ranges, reading_factors
from beliefbot.maps import Map, Pose
from beliefbot.maps.files import write_text_atomic
from beliefbot.robot import read_log

from .brain import Brain, Hook, Update
from .runs import ReplaySettings, RunError, default_sensor, log_world, replay


@dataclass(frozen=True)
class Pairs:
    """Readings and the nominal ranges at the poses they were taken from, both (N, n_sonars) m."""

    expected: np.ndarray
    observed: np.ndarray
    max_range: float
    #: how many readings came from true poses and how many from confident estimates
    from_truth: int
    from_estimates: int
    #: where the logs' sonars point [rad, robot frame], one per column
    bearings_rad: tuple[float, ...] | None = None


class _LeaveOneSonarOut(Hook):
    """At each confident update (at least ``min_confidence`` of the mass near the best pose),
    the pose each sonar's reading is paired with: the centre of the most likely cell, near the
    best one, of the belief divided by that sonar's own factor of the reading. ``chosen``:
    (step, poses ndarray (n_sonars, 3) [m, m, rad]) per confident update."""

    def __init__(self, world: Map, min_confidence: float):
        self.world = world
        self.min_confidence = min_confidence
        self.chosen: list[tuple[int, np.ndarray]] = []
        self._bins = self._log_lut = None

    def on_update(self, brain: Brain, update: Update) -> None:
        f = brain.filter
        g = f.grid
        belief = f.belief
        if quality(g, belief, update.best_pose).mass_near_truth < self.min_confidence:
            return
        geometry = g.geometry
        n = geometry.n_sonars
        if self._bins is None:
            self._bins = expected_range_bins(self.world, g, geometry).bins
            self._log_lut = f.sensor.log_lut(n, geometry.max_range)
        factors, _ = reading_factors(self._log_lut, quantize_ranges(update.sonar, geometry.max_range))
        ix, iy, it = neighbourhood(g, f.best_indices())
        expected = self._bins[np.ix_(it, ix, iy)].transpose(1, 2, 0, 3)   # (wx, wy, wt, n_sonars)
        own = factors[np.arange(n), expected]
        window = belief[np.ix_(ix, iy, it)][..., None]
        without = np.divide(window, own, out=np.zeros(own.shape), where=own > 0)
        poses = np.empty((n, 3))
        for k in range(n):
            cx, cy, ct = np.unravel_index(int(np.argmax(without[..., k])), without.shape[:3])
            poses[k] = g.indices_to_pose(int(ix[cx]), int(iy[cy]), int(it[ct])).to_list()
        self.chosen.append((update.step, poses))


def cell_centres(world: Map, poses: np.ndarray, grid_shape: tuple[int, int, int], geometry) -> np.ndarray:
    """Poses (N, 3) [m, m, rad] moved to the centre of their cell of a grid of ``grid_shape``."""
    grid = PoseGrid(world, *grid_shape, geometry=geometry)
    return np.array([grid.indices_to_pose(*grid.pose_to_indices(Pose(*p))).to_list() for p in poses]).reshape(-1, 3)


def reading_pairs(logs: list[str | Path], *, world: str | None = None, min_confidence: float = 0.5,
                  grid: tuple[int, int, int] | None = None, use_truth: bool = True,
                  sensor: SensorModel | None = None) -> Pairs:
    """All the (expected, observed) pairs of the given logs.

    grid: take the nominal ranges at the centre of the pose's cell of this grid (and replay logs
    without truth on it); use_truth False: ignore true poses even where the log has them (to
    check a calibration from estimates against one from the truth); sensor: the model the filter
    replays logs without truth with (default: the log's). Logs without truth are replayed with
    an update at every step, so every confident step's reading is paired (at the log's own
    update rate, a few dozen readings would carry the no-echo weight)."""
    expected, observed = [], []
    from_truth = from_estimates = 0
    max_range = bearings = None
    for path in logs:
        log = read_log(path)
        geometry = log.header.geometry
        if max_range is not None and geometry.max_range != max_range:
            raise RunError(f"{path}: sonar max_range {geometry.max_range} differs from the other logs' {max_range}")
        max_range = geometry.max_range
        ring = tuple(s.theta for s in geometry.sonars)
        if bearings is not None and ring != bearings:
            raise RunError(f"{path}: its {len(ring)} sonars are not mounted as the other logs' {len(bearings)}")
        bearings = ring
        world_map = log_world(log, world)
        n = geometry.n_sonars
        if use_truth and all(step.true_pose is not None for step in log.steps):
            poses = np.array([step.true_pose.to_list() for step in log.steps])
            readings = np.array([step.sonar for step in log.steps])
            from_truth += len(poses)
        else:
            hook = _LeaveOneSonarOut(world_map, min_confidence)
            replay(log, ReplaySettings(world=world, grid=grid, sensor=sensor, update_every=1), hooks=[hook])
            poses = np.array([p for _, p in hook.chosen]).reshape(-1, n, 3)
            readings = np.array([log.steps[step - 1].sonar for step, _ in hook.chosen]).reshape(-1, n)
            from_estimates += len(poses)
        # poses: (N, 3), one per step, or (N, n_sonars, 3), one per reading
        flat = poses.reshape(-1, 3)
        if grid is not None:
            flat = cell_centres(world_map, flat, grid, geometry)
        ranges = ranges_at_poses(world_map, flat, geometry)
        if poses.ndim == 3:  # sonar k's nominal range at sonar k's pose
            ranges = ranges.reshape(-1, n, n)[:, np.arange(n), np.arange(n)]
        expected.append(ranges)
        observed.append(readings)
    e, o = np.concatenate(expected), np.concatenate(observed)
    if len(e) == 0:
        raise RunError(f"no readings to calibrate with: no true poses, and the filter was never "
                       f"confident (>= {min_confidence:.0%} of its mass near its best pose)")
    return Pairs(e, o, float(max_range), from_truth, from_estimates, bearings)


#: replay-and-fit rounds of a calibration without truth. From the beam model's zero bias the
#: fitted hit bias moves a round at a time toward a fixed point; the weights and sigma settle
#: in two or three rounds, the bias in about five
ROUNDS = 5


def calibrate_from_estimates(logs: list[str | Path], start: SensorModel, *, grid: tuple[int, int, int] | None,
                             rounds: int = ROUNDS, world: str | None = None,
                             min_confidence: float = 0.5) -> tuple[Pairs, RangeBeamSensor]:
    """A RangeBeamSensor from logs without true poses (a real robot's), true poses ignored.

    Round one replays the logs with ``start`` and pairs the readings of its confident updates
    with their cells (reading_pairs); each further round replays with the model the previous one
    fitted (a model closer to the sonar finds the right cell more often, and is confident in more
    places). A hit bias and an offset of the pose along the robot's heading explain the front
    sonars' readings alike, so the bias moves to its value over rounds rather than in one.
    grid: the filter's grid (None: each log's own). Returns the last round's pairs and model."""
    model: SensorModel = start
    for _ in range(max(1, rounds)):
        pairs = reading_pairs(logs, world=world, min_confidence=min_confidence, grid=grid, use_truth=False,
                              sensor=model)
        model = fit_range_beam(pairs.expected, pairs.observed, pairs.max_range, bearings_rad=pairs.bearings_rad).model
    return pairs, model


def split_log(path: str | Path, folder: str | Path) -> tuple[Path, Path]:
    """A log cut at its middle line into two whole logs, folder/first/log.jsonl and
    folder/second/log.jsonl, each with the original header (its map named by absolute path
    when the map file lay beside the log, and no kidnapping, whose step no longer applies)."""
    path = Path(path)
    log = read_log(path)  # checked whole before anything is written
    lines = path.read_text(encoding="utf-8").splitlines()
    header = json.loads(lines[0])
    name = ReplaySettings.from_header(log.header.extra, str(path)).world or log.header.map_name
    beside = path.parent / Path(name).name
    if not Path(name).is_absolute() and not Path(name).exists() and beside.exists():
        header["world"] = str(beside.resolve())
    header.pop("kidnap_at", None)
    body = lines[1:len(log.steps) + 1]
    if len(body) < 4:
        raise RunError(f"{path}: {len(body)} steps; a log needs at least 4 to be split in halves")
    middle = len(body) // 2
    out = []
    for part, rows in (("first", body[:middle]), ("second", body[middle:])):
        target = Path(folder) / part / "log.jsonl"
        target.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(target, "\n".join([json.dumps(header)] + rows) + "\n")
        out.append(target)
    return out[0], out[1]


@dataclass(frozen=True)
class Holdout:
    """A calibration without truth fitted on the first halves of logs and judged on the second
    halves: ``evidence`` maps "fitted" and each rival's name to the mean over the second halves
    of their replay's mean log evidence per update (natural log)."""

    model: RangeBeamSensor
    evidence: dict[str, float]
    readings: int


def holdout(logs: list[str | Path], start: SensorModel, rivals: dict[str, SensorModel | None], folder: str | Path, *,
            grid: tuple[int, int, int] | None, rounds: int = ROUNDS, world: str | None = None,
            min_confidence: float = 0.5) -> Holdout:
    """``calibrate_from_estimates`` on the logs' first halves (split_log into ``folder``), then
    every second half replayed with the fitted model and with each rival (None: the default a
    replay of it chooses, runs.default_sensor), on ``grid`` (None: the log's, else the lab's)."""
    halves = [split_log(p, Path(folder) / f"log{i}") for i, p in enumerate(logs)]
    pairs, model = calibrate_from_estimates([a for a, _ in halves], start, grid=grid, rounds=rounds, world=world,
                                            min_confidence=min_confidence)
    evidence = {}
    for label, m in {"fitted": model, **rivals}.items():
        scores = [replay(b, ReplaySettings(world=world, grid=grid, sensor=m or default_sensor(read_log(b).header.geometry)))
                  .summary.mean_log_evidence for _, b in halves]
        evidence[label] = float(np.mean(scores))
    return Holdout(model, evidence, int(pairs.expected.size))
