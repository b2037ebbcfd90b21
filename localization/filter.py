"""The grid Bayes filter over poses: predict with odometry, correct with the sonar ring.

The belief is a histogram over PoseGrid cells, indexed [ix, iy, itheta], zero on cells the
robot cannot occupy. One update is

    predict:  t = free * (theta-kernel * y-kernel * x-kernel)(b)          (motion.py)
              b' = ((1 - eps) t + eps/N free) / sum(...)                 (jump, renormalise)
    correct:  b'' = b' Pr(o | s) / sum(...)                               (sensor.py)

with eps the jump probability and N the number of occupiable cells. The jump term is added
before renormalising: the robot either moved by the kernel or jumped to a random occupiable
cell, and mass that the kernel moved off the map or into obstacles is gone, which is Bayes'
rule given that the robot is somewhere it can be. Pr(o | s) is the product over sonars of the
model's table at the cell's quantised expected range and the quantised reading.

Two implementations of the same arithmetic: ``backend="numba"`` (the default, filter_numba:
the predict is held until the next correct, and both run in one pass over memory, the
compiled kernels of filter_kernels; on large grids, once the belief is concentrated, updates
are selective, an approximation described in selective.py) and ``backend="numpy"``,
filter_reference, a plain reference written for clarity, which the tests hold the fast one to.
This module is the filter's interface: its settings, their checks, and what it reports.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Pose, wrap_angles

from . import render
from .errors import LocalizationError
from .estimate import PoseEstimate, estimate_in_window, neighbourhood
from .filter_numba import NumbaBelief
from .filter_reference import DEGENERATE_EVIDENCE, NumpyBelief
from .grid import PoseGrid
from .metrics import Quality, quality
from .motion import MotionModel
from .ranges import RangeBins, expected_range_bins
from .selective import SELECTIVE_MIN_CELLS
from .sensor import LAB_SENSOR, SensorModel, quantize_ranges, reading_factors

__all__ = ["GridFilter", "Correction", "PoseSpread", "DEGENERATE_EVIDENCE", "LAB_MOTION", "BACKENDS",
           "THREADS_ENV", "PARALLEL_MIN_CELLS", "default_threads"]

#: grids smaller than this run on one thread by default: starting threads costs more than it saves
PARALLEL_MIN_CELLS = 200_000
#: the most threads the default uses (more can be asked for): the update is bound by memory and
#: the table look-ups, and two threads are what it has been measured with
DEFAULT_MAX_THREADS = 2
#: the default uses one thread per this many usable cores: a parallel update waits for its
#: slowest thread, so it pays only where a core is left for the rest of the process (the
#: simulator, video, a live view) and of the machine
CORES_PER_THREAD = 2
#: the environment variable that, when set, is the default thread count
THREADS_ENV = "BELIEFBOT_FILTER_THREADS"
# set_pose treats a zero spread as this (m, rad): the nearest cell takes everything
_TINY_SPREAD = 1e-9

BACKENDS = ("numba", "numpy")
#: the default models: the lab's Gaussian sonars (sigma 0.5 m) and MotionModel's defaults
LAB_MOTION = MotionModel()


@dataclass(frozen=True)
class PoseSpread:
    """How wide a belief ``GridFilter.set_pose`` makes: standard deviations in metres, radians."""

    sigma_xy_m: float = 0.1
    sigma_theta_rad: float = math.radians(10.0)


@dataclass(frozen=True)
class Correction:
    """What one ``correct`` did.

    degenerate: no cell explains the reading under the current belief (its evidence is below
        1e-150 of a perfect match): the belief was left as the prediction made it.
    log_evidence: log Pr(o | belief) = log sum_s b(s) Pr(o | s), natural log, Pr over the
        quantised range bins; -inf only if it underflows even in log space (never in practice).
    lost_mass: the share of the belief that the preceding predict moved off the map or into
        unoccupiable cells (0 when no predict preceded this correct).
    """

    degenerate: bool
    log_evidence: float
    lost_mass: float


class GridFilter:
    """Bayes filter over ``grid`` with the expected-range ``table``.

    table: ndarray (nx, ny, ntheta, n_sonars), metres, the nominal reading of each sonar in
    each cell (``expected_ranges``), quantised to 2 cm bins here; or those bins already made
    (``RangeBins``, see ``for_grid``), which is all the filter keeps. Any number of sonars.
    motion, sensor: the models (the lab's by default: sigma 0.5 m Gaussian sonars); a sensor
    model that learns (adaptive.AdaptiveSensor) is re-estimated after each correct from the
    belief near its mode, its state in ``learner``. backend:
    "numba" or "numpy". selective: update only the cells holding the mass once the belief is
    concentrated (numba only; None: on grids of SELECTIVE_MIN_CELLS or more), see selective.py.
    threads: for the numba backend, the number of chunks of x rows an update is split into,
    each on its own thread (at most nx); None: ``default_threads(grid)``. The arithmetic per
    cell is the same however many, so the result does not depend on the choice.
    """

    def __init__(self, grid: PoseGrid, table: np.ndarray | RangeBins, *, motion: MotionModel = LAB_MOTION,
                 sensor: SensorModel = LAB_SENSOR, backend: str = "numba",
                 threads: int | None = None, selective: bool | None = None):
        if backend not in BACKENDS:
            raise LocalizationError(f"filter backend {backend!r}; expected one of {', '.join(BACKENDS)}")
        if not isinstance(motion, MotionModel):
            raise LocalizationError(f"motion model {motion!r}; expected a MotionModel")
        if not isinstance(sensor, SensorModel):
            raise LocalizationError(f"sensor model {sensor!r}; expected a SensorModel")
        geometry = grid.geometry
        n_sonars = geometry.n_sonars
        self._max_range = float(geometry.max_range)
        bins = _table_bins(grid, table, self._max_range)
        sensor.check_sonars(n_sonars, source=f"sensor model {sensor.model}")
        if selective is not None and not isinstance(selective, bool):
            raise LocalizationError(f"selective={selective!r}: expected True, False or None")
        self.grid = grid
        self.motion = motion
        self.sensor = sensor
        self.backend = backend
        self._log_lut = sensor.log_lut(n_sonars, self._max_range)
        #: the model's learning state, if it learns while the filter runs (adaptive.py)
        self.learner = sensor.learner(n_sonars, self._max_range)
        self._free = np.ascontiguousarray(grid.free)
        self._n_free = int(self._free.sum()) * grid.ntheta
        if self._n_free == 0:
            raise LocalizationError(f"{grid!r}: no cell of the grid can hold the robot")
        if backend == "numba":
            if threads is None:
                threads = default_threads(grid)
            elif not (isinstance(threads, (int, np.integer)) and threads >= 1):
                raise LocalizationError(f"threads={threads!r}: expected a positive integer or None")
            if selective is None:
                selective = grid.size >= SELECTIVE_MIN_CELLS
            self._impl = NumbaBelief(grid, bins, self._free, self._n_free, int(threads), selective)
            #: chunks an update is split into, each on its own thread when more than one
            self.threads = self._impl.chunks
        else:
            if selective:
                raise LocalizationError("selective updates need backend='numba'")
            self._impl = NumpyBelief(grid, bins.transpose(1, 2, 0, 3), self._free, self._n_free)
            self.threads = 1
        #: whether updates go selective once the belief is concentrated (numba backend)
        self.selective = bool(selective)
        self._factors: np.ndarray | None = None
        self._log_peak = 0.0
        self.last_correction: Correction | None = None
        self.reset_uniform()

    @classmethod
    def for_grid(cls, grid: PoseGrid, *, cache: bool = True, progress: bool | None = None,
                 **options) -> GridFilter:
        """The filter over ``grid`` with its table built (or read from the cache) straight into
        range bins: the float32 table is never held whole, so memory stays near what the
        belief and the bins need. ``options`` as for the constructor."""
        return cls(grid, expected_range_bins(grid.map, grid, grid.geometry, cache=cache, progress=progress),
                   **options)

    # -- state ---------------------------------------------------------------------------

    @property
    def belief(self) -> np.ndarray:
        """A copy of the belief: ndarray (nx, ny, ntheta) float64, sums to 1, 0 where blocked."""
        return self._impl.belief()

    @property
    def log_belief(self) -> np.ndarray:
        """log of the belief: ndarray (nx, ny, ntheta) float64, -inf exactly where it is 0."""
        with np.errstate(divide="ignore"):
            return np.log(self._impl.belief())

    def reset_uniform(self) -> None:
        """Forget everything: the uniform belief over occupiable cells."""
        self._impl.set_product(self._free / self._n_free, np.ones(self.grid.ntheta))

    def set_pose(self, pose: Pose, spread: PoseSpread | tuple[float, float] = PoseSpread()) -> None:
        """Believe the robot is near ``pose``: a Gaussian of ``spread`` over occupiable cells.

        spread: PoseSpread or (sigma_xy_m, sigma_theta_rad); zeros give the single cell of
        ``pose`` (or, if that cell is blocked, the nearest occupiable ones).
        """
        if not isinstance(spread, PoseSpread):
            spread = PoseSpread(*spread)
        sxy, sth = float(spread.sigma_xy_m), float(spread.sigma_theta_rad)
        if not (math.isfinite(sxy) and math.isfinite(sth) and sxy >= 0 and sth >= 0):
            raise LocalizationError(f"pose spread {spread}: expected finite non-negative sigmas")
        g = self.grid
        g.pose_to_indices(pose)  # a pose outside the map is an error
        # a zero sigma becomes a tiny one: all the mass goes to the nearest occupiable cell(s)
        sxy, sth = max(sxy, _TINY_SPREAD), max(sth, _TINY_SPREAD)
        d2 = (g.xs[:, None] - pose.x) ** 2 + (g.ys[None, :] - pose.y) ** 2
        dth = wrap_angles(g.thetas - pose.theta)
        # separable: a Gaussian in (x, y) over occupiable cells times one in theta
        log_xy = np.where(self._free, -d2 / (2 * sxy ** 2), -np.inf)
        log_t = -dth ** 2 / (2 * sth ** 2)
        w_xy, w_t = np.exp(log_xy - log_xy.max()), np.exp(log_t - log_t.max())
        self._impl.set_product(w_xy / w_xy.sum(), w_t / w_t.sum())

    # -- the update ----------------------------------------------------------------------

    def predict(self, delta: Pose) -> None:
        """Move the belief by the odometry ``delta`` (``new_odom.relative_to(old_odom)``)."""
        self._impl.predict(self.motion.kernels(delta, self.grid))

    def predict_gap(self, most: tuple[float, float]) -> None:
        """Spread the belief by a motion nobody saw, between none and ``most`` = (forward [m],
        turn [rad]) (a lost link; MotionModel.gap_motion)."""
        mean, sigma_xy, sigma_theta = self.motion.gap_motion(most)
        self._impl.predict(self.motion.kernels(mean, self.grid, sigmas=(sigma_xy, sigma_theta)))

    def correct(self, ranges: np.ndarray) -> Correction:
        """Fold in one reading: ranges ndarray (n_sonars,) metres; max_range means no echo."""
        r = np.asarray(ranges, dtype=np.float64)
        n = self.grid.geometry.n_sonars
        if r.shape != (n,):
            raise LocalizationError(f"sonar reading of shape {r.shape}; expected ({n},)")
        if not np.all(np.isfinite(r)) or r.min() < 0:
            raise LocalizationError(f"sonar reading {r.tolist()}: expected finite ranges >= 0 m")
        observed = quantize_ranges(r, self._max_range)
        self._factors, self._log_peak = reading_factors(self._log_lut, observed)
        sums = self._impl.correct(self._factors)
        if sums.degenerate:
            log_evidence = self._impl.log_evidence(self._log_lut, observed)
        else:
            log_evidence = math.log(sums.evidence) + self._log_peak
            if self.learner is not None:
                self._learn(observed)
        self.last_correction = Correction(sums.degenerate, log_evidence, sums.lost_mass)
        return self.last_correction

    def _learn(self, observed: np.ndarray) -> None:
        """Teach the learner the corrected belief near its mode; take its table if it refits."""
        ix, iy, it = neighbourhood(self.grid, self.best_indices())
        n = self.grid.geometry.n_sonars
        lut = self.learner.observe(self._impl.bins_at(ix, iy, it).reshape(-1, n),
                                   self._impl.values(ix, iy, it).ravel(), observed, corrected=True)
        if lut is not None:
            self._log_lut = lut

    def likelihood(self) -> np.ndarray:
        """Pr(o | s) of the last reading relative to a perfect match: ndarray (nx, ny, ntheta)
        float64 in [0, 1], 0 where blocked; all ones before the first reading."""
        if self._factors is None:
            return np.broadcast_to(self._free[:, :, None], self.grid.shape).astype(np.float64)
        return self._impl.likelihood(self._factors)

    @property
    def degenerate(self) -> bool:
        """True when the last correct found the reading impossible everywhere (and ignored it)."""
        return self.last_correction is not None and self.last_correction.degenerate

    # -- estimates -----------------------------------------------------------------------

    def best_indices(self) -> tuple[int, int, int]:
        """The most likely cell (ix, iy, itheta); ties go to the first in [ix, iy, itheta] order."""
        return self._impl.argmax()

    def best_pose(self) -> Pose:
        """The centre of the most likely cell."""
        return self.grid.indices_to_pose(*self.best_indices())

    def estimate(self) -> PoseEstimate:
        """The sub-cell pose near the belief's mode (on each axis the mean of a Gaussian fitted
        to the neighbourhood's cell masses, localization.estimate), with the neighbourhood's
        covariance and mass; reads only that neighbourhood of the belief."""
        ix, iy, it = neighbourhood(self.grid, self.best_indices())
        return estimate_in_window(self.grid, self._impl.values(ix, iy, it), ix, iy, it)

    @property
    def selective_updates(self) -> int:
        """How many updates so far were selective."""
        return self._impl.selective_updates

    @property
    def selective_active(self) -> bool:
        """True while the belief is held as a window and updates are selective."""
        return self._impl.selective_active

    # -- what a run asks of any filter (localization.protocol.Filter) ----------------------

    @property
    def map(self):
        """The map the filter localizes in (its grid's)."""
        return self.grid.map

    def quality(self, true_pose: Pose, *, estimate: PoseEstimate | None = None) -> Quality:
        """The belief's quality figures against the truth (metrics.quality); ``estimate``: this
        filter's own estimate(), if the caller has it already."""
        return quality(self.grid, self.belief, true_pose, estimate=estimate)

    def render_frame(self, *, update: int | None = None, step: int | None = None,
                     previous_best: Pose | None = None, delta: Pose | None = None,
                     true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                     width_px: int = 400) -> np.ndarray:
        """One video frame of this filter: the belief and Pr(o|s) panels (render.render_frame);
        (H, W, 3) uint8 BGR."""
        return render.render_frame(self.grid, self.belief, self.likelihood(), update=update, step=step,
                                   previous_best=previous_best, delta=delta, true_pose=true_pose,
                                   estimate=estimate, width_px=width_px)

    def __repr__(self) -> str:
        return f"GridFilter({self.grid!r}, sensor={self.sensor.model}, backend={self.backend!r})"


def default_threads(grid: PoseGrid) -> int:
    """The thread count a GridFilter over ``grid`` uses when none is given: the environment's
    BELIEFBOT_FILTER_THREADS if set (a positive integer); else one on grids of fewer than
    PARALLEL_MIN_CELLS cells, and on larger ones one per CORES_PER_THREAD cores this process
    may run on, at least one and at most DEFAULT_MAX_THREADS. Decided from the grid and the
    machine, never by timing it."""
    value = os.environ.get(THREADS_ENV)
    if value is not None:
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise LocalizationError(f"{THREADS_ENV}={value!r}: expected a positive integer")
        return n
    if grid.size < PARALLEL_MIN_CELLS:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(DEFAULT_MAX_THREADS, cores // CORES_PER_THREAD))


def _table_bins(grid: PoseGrid, table, max_range: float) -> np.ndarray:
    """The filter's bins from a float table (nx, ny, ntheta, n_sonars) metres or RangeBins:
    ndarray (ntheta, nx, ny, n_sonars) uint8."""
    shape = grid.shape + (grid.geometry.n_sonars,)
    if isinstance(table, RangeBins):
        want = (grid.ntheta, grid.nx, grid.ny, shape[3])
        if table.bins.shape != want or table.bins.dtype != np.uint8 or table.max_range != max_range:
            raise LocalizationError(f"range bins {table.bins.dtype} {table.bins.shape} up to {table.max_range} m; "
                                    f"the grid {grid!r} needs uint8 {want} up to {max_range} m")
        return table.bins
    table = np.asarray(table)
    if table.shape != shape:
        raise LocalizationError(f"expected-range table of shape {table.shape}; the grid "
                                f"{grid!r} needs {shape}")
    if not np.issubdtype(table.dtype, np.floating) or not np.all(np.isfinite(table)) or table.min() < 0:
        raise LocalizationError("expected-range table: expected finite non-negative float ranges [m]")
    return np.ascontiguousarray(quantize_ranges(table, max_range).transpose(2, 0, 1, 3))

