"""Sonar calibration from recorded runs: pair each reading with the nominal ranges where it was taken.

Simulated runs know their true poses, so every step counts. Real runs do not: the filter is
replayed over the log and the readings taken where its belief was confident (most of its mass
within 0.25 m and 15 degrees of its best pose) are paired with that best pose.

With ``grid`` given, the nominal ranges are those of the grid cell the pose falls in (its
centre), which is what the filter compares a reading with: the model then learns the sonar as
the filter on that grid sees it, the spread of the nominal range across a cell included. A true
pose and a confident best cell then give the same pairs whenever the filter has the right cell,
which is why a calibration from a real robot's logs can match one from the truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beliefbot.localization import PoseGrid, SensorModel
from beliefbot.localization.calibration import fit_range_beam
from beliefbot.localization.metrics import quality
from beliefbot.localization.ranges import ranges_at_poses
from beliefbot.localization.sensor import RangeBeamSensor
from beliefbot.maps import Map, Pose
from beliefbot.robot import read_log

from .brain import Brain, Hook, Update
from .runs import ReplaySettings, RunError, log_world, replay


@dataclass(frozen=True)
class Pairs:
    """Readings and the nominal ranges at the poses they were taken from, both (N, n_sonars) m."""

    expected: np.ndarray
    observed: np.ndarray
    max_range: float
    #: how many readings came from true poses and how many from confident estimates
    from_truth: int
    from_estimates: int


class _Confidence(Hook):
    def __init__(self):
        self.confident: list[tuple[int, float]] = []

    def on_update(self, brain: Brain, update: Update) -> None:
        near = quality(brain.filter.grid, brain.filter.belief, update.best_pose).mass_near_truth
        self.confident.append((update.step, near))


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
    replays logs without truth with (default: the log's)."""
    expected, observed = [], []
    from_truth = from_estimates = 0
    max_range = None
    for path in logs:
        log = read_log(path)
        geometry = log.header.geometry
        if max_range is not None and geometry.max_range != max_range:
            raise RunError(f"{path}: sonar max_range {geometry.max_range} differs from the other logs' {max_range}")
        max_range = geometry.max_range
        world_map = log_world(log, world)
        if use_truth and all(step.true_pose is not None for step in log.steps):
            poses = np.array([step.true_pose.to_list() for step in log.steps])
            readings = np.array([step.sonar for step in log.steps])
            from_truth += len(poses)
        else:
            hook = _Confidence()
            result = replay(log, ReplaySettings(world=world, grid=grid, sensor=sensor), hooks=[hook])
            chosen = [(u, step) for u, (step, near) in zip(result.updates, hook.confident) if near >= min_confidence]
            poses = np.array([u.best_pose.to_list() for u, _ in chosen]).reshape(-1, 3)
            readings = np.array([log.steps[step - 1].sonar for _, step in chosen]).reshape(-1, geometry.n_sonars)
            from_estimates += len(poses)
        if grid is not None:
            poses = cell_centres(world_map, poses, grid, geometry)
        expected.append(ranges_at_poses(world_map, poses, geometry))
        observed.append(readings)
    e, o = np.concatenate(expected), np.concatenate(observed)
    if len(e) == 0:
        raise RunError(f"no readings to calibrate with: no true poses, and the filter was never "
                       f"confident (>= {min_confidence:.0%} of its mass near its best pose)")
    return Pairs(e, o, float(max_range), from_truth, from_estimates)


def calibrate_from_estimates(logs: list[str | Path], start: SensorModel, *, grid: tuple[int, int, int] | None,
                             rounds: int = 2, world: str | None = None,
                             min_confidence: float = 0.5) -> tuple[Pairs, RangeBeamSensor]:
    """A RangeBeamSensor from logs without true poses (a real robot's), true poses ignored.

    Round one replays the logs with ``start`` and pairs the readings of its confident updates
    with their best cells; each further round replays with the model the previous one fitted
    (a model closer to the sonar finds the right cell more often, and is confident in more
    places). grid: the filter's grid (None: each log's own). Returns the last round's pairs and
    model."""
    model: SensorModel = start
    for _ in range(max(1, rounds)):
        pairs = reading_pairs(logs, world=world, min_confidence=min_confidence, grid=grid, use_truth=False,
                              sensor=model)
        model = fit_range_beam(pairs.expected, pairs.observed, pairs.max_range).model
    return pairs, model
