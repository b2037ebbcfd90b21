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

Two implementations of the same arithmetic: ``backend="numba"`` (the default: the predict is
held until the next correct, and both run in one pass over memory; on large grids, once the
belief is concentrated, updates are selective, an approximation described at _NumbaBelief)
and ``backend="numpy"``, a plain reference written for clarity, which the tests hold the fast
one to.
"""

from __future__ import annotations

import math
import time
import types
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from beliefbot.maps import Pose, wrap_angles

from .errors import LocalizationError
from .estimate import PoseEstimate, estimate_in_window, neighbourhood
from .grid import PoseGrid
from .motion import MotionKernels, MotionModel
from .ranges import RangeBins, expected_range_bins
from .sensor import LAB_SENSOR, SensorModel, quantize_ranges, reading_factors

#: a correct whose evidence (relative to a perfect match everywhere) is below this is refused
DEGENERATE_EVIDENCE = 1e-150
#: posterior values below this (before normalising) are flushed to zero
_FLUSH = 1e-300
# grids smaller than this run single-threaded: starting threads costs more than it saves
_PARALLEL_MIN_CELLS = 200_000
# on larger grids the update is split into this many chunks of x rows by default
_AUTO_CHUNKS = 2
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
    motion, sensor: the models (the lab's by default: sigma 0.5 m Gaussian sonars). backend:
    "numba" or "numpy". selective: update only the cells holding the mass once the belief is
    concentrated (numba only; None: on grids of SELECTIVE_MIN_CELLS or more), see _NumbaBelief.
    threads: for the numba backend, the number of chunks of x rows an update is split
    into, each on its own thread. The default (None) splits grids of 200 000 cells or more in
    two and runs the chunks on two threads or one after the other on one, whichever the last
    updates found faster: on a machine shared with other work, one thread is often quicker.
    Either way the arithmetic is the same, so the result does not depend on the choice.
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
        self._free = np.ascontiguousarray(grid.free)
        self._n_free = int(self._free.sum()) * grid.ntheta
        if self._n_free == 0:
            raise LocalizationError(f"{grid!r}: no cell of the grid can hold the robot")
        if backend == "numba":
            if threads is not None and not (isinstance(threads, (int, np.integer)) and threads >= 1):
                raise LocalizationError(f"threads={threads!r}: expected a positive integer or None")
            if selective is None:
                selective = grid.size >= SELECTIVE_MIN_CELLS
            self._impl = _NumbaBelief(grid, bins, self._free, self._n_free, threads, selective)
            #: chunks an update is split into, each on its own thread when run in parallel
            self.threads = self._impl.chunks
        else:
            if selective:
                raise LocalizationError("selective updates need backend='numba'")
            self._impl = _NumpyBelief(grid, bins.transpose(1, 2, 0, 3), self._free, self._n_free)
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
        self.last_correction = Correction(sums.degenerate, log_evidence, sums.lost_mass)
        return self.last_correction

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
        return getattr(self._impl, "selective_updates", 0)

    @property
    def selective_active(self) -> bool:
        """True while the belief is held as a window and updates are selective."""
        return getattr(self._impl, "_win", None) is not None

    def __repr__(self) -> str:
        return f"GridFilter({self.grid!r}, sensor={self.sensor.model}, backend={self.backend!r})"


@dataclass(frozen=True)
class _Sums:
    """What a correct pass measured: all figures relative to a normalised prior."""

    degenerate: bool
    evidence: float      # sum_s b(s) prod_i factors  (== Pr(o|b) / exp(log_peak))
    lost_mass: float


# -- the reference: plain numpy, public layout ------------------------------------------------

def _shift_add(out: np.ndarray, src: np.ndarray, d: int, w: float, axis: int) -> None:
    """out += w * src shifted by d cells along axis (mass moving off the end is lost)."""
    n = src.shape[axis]
    if w == 0.0 or abs(d) >= n:
        return
    dst = [slice(None)] * src.ndim
    org = [slice(None)] * src.ndim
    dst[axis] = slice(max(d, 0), n + min(d, 0))
    org[axis] = slice(max(-d, 0), n - max(d, 0))
    out[tuple(dst)] += w * src[tuple(org)]


def predict_reference(belief: np.ndarray, kernels: MotionKernels, free: np.ndarray,
                      n_free: int) -> tuple[np.ndarray, float]:
    """The motion update, written plainly: belief (nx, ny, ntheta) sums to 1 -> (new belief, lost mass)."""
    nt = belief.shape[2]
    bx = np.zeros_like(belief)
    by = np.zeros_like(belief)
    for k in range(nt):
        for j, w in enumerate(kernels.x_weights[k]):
            _shift_add(bx[:, :, k], belief[:, :, k], int(kernels.x_base[k]) + j, float(w), axis=0)
        for j, w in enumerate(kernels.y_weights[k]):
            _shift_add(by[:, :, k], bx[:, :, k], int(kernels.y_base[k]) + j, float(w), axis=1)
    t = np.zeros_like(belief)
    for j, w in enumerate(kernels.theta_weights):
        t += w * np.roll(by, kernels.theta_base + j, axis=2)
    mask = np.broadcast_to(free[:, :, None], belief.shape)
    t *= mask
    eps = kernels.jump_probability
    num = (1.0 - eps) * t + (eps / n_free) * mask
    total = num.sum()
    lost = 1.0 - float(t.sum())
    if not total > _FLUSH:  # everything moved into walls and nothing may jump: start over
        return mask / float(n_free), lost
    return num / total, lost


def correct_reference(belief: np.ndarray, table_q: np.ndarray,
                      factors: np.ndarray) -> tuple[np.ndarray, _Sums]:
    """The sensor update, written plainly: belief (nx, ny, ntheta) sums to 1, table_q
    (nx, ny, ntheta, n_sonars) uint8 bins, factors (n_sonars, 256) -> (posterior, sums)."""
    p = np.prod(factors[np.arange(factors.shape[0]), table_q], axis=-1)
    v = belief * p
    v[v < _FLUSH] = 0.0
    z = float(v.sum())
    if z < DEGENERATE_EVIDENCE:
        return belief, _Sums(True, z, 0.0)
    return v / z, _Sums(False, z, 0.0)


def _log_evidence(table_q: np.ndarray, belief: np.ndarray, log_lut: np.ndarray,
                  observed: np.ndarray) -> float:
    """log sum_s b(s) Pr(o | s) computed in log space, for readings too unlikely for the linear
    product; table_q (..., n_sonars) and belief (...) in the same layout."""
    columns = log_lut[np.arange(len(observed)), :, observed]  # (n_sonars, 256)
    ll = columns[np.arange(len(observed)), table_q].sum(axis=-1)
    with np.errstate(divide="ignore"):
        lb = np.log(belief) + ll
    m = float(lb.max())
    return m + math.log(float(np.exp(lb - m).sum())) if math.isfinite(m) else -math.inf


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


class _NumpyBelief:
    """The reference backend: a normalised float64 belief in the public layout, eager updates."""

    def __init__(self, grid: PoseGrid, table_q: np.ndarray, free: np.ndarray, n_free: int):
        self._table_q = table_q
        self._free = free
        self._n_free = n_free
        self._b = np.zeros(grid.shape)
        self._lost = 0.0

    def set_product(self, b_xy: np.ndarray, b_theta: np.ndarray) -> None:
        """The belief b_xy[ix, iy] * b_theta[itheta]."""
        self._b = b_xy[:, :, None] * b_theta[None, None, :]
        self._lost = 0.0

    def belief(self) -> np.ndarray:
        return self._b.copy()

    def predict(self, kernels: MotionKernels) -> None:
        self._b, self._lost = predict_reference(self._b, kernels, self._free, self._n_free)

    def correct(self, factors: np.ndarray) -> _Sums:
        self._b, sums = correct_reference(self._b, self._table_q, factors)
        sums = _Sums(sums.degenerate, sums.evidence, self._lost)
        self._lost = 0.0
        return sums

    def log_evidence(self, log_lut: np.ndarray, observed: np.ndarray) -> float:
        return _log_evidence(self._table_q, self._b, log_lut, observed)

    def likelihood(self, factors: np.ndarray) -> np.ndarray:
        p = np.prod(factors[np.arange(factors.shape[0]), self._table_q], axis=-1)
        return p * self._free[:, :, None]

    def argmax(self) -> tuple[int, int, int]:
        return tuple(int(i) for i in np.unravel_index(int(np.argmax(self._b)), self._b.shape))

    def values(self, ix: np.ndarray, iy: np.ndarray, it: np.ndarray) -> np.ndarray:
        return self._b[np.ix_(ix, iy, it)]


# -- the fast backend: numba, theta-major layout, predict fused into the next correct ---------

@dataclass(frozen=True)
class _Box:
    """Cells x0 <= ix < x1, y0 <= iy < y1 (every heading)."""

    x0: int
    x1: int
    y0: int
    y1: int

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def grown(self, rx: int, ry: int, nx: int, ny: int) -> _Box:
        return _Box(max(0, self.x0 - rx), min(nx, self.x1 + rx), max(0, self.y0 - ry), min(ny, self.y1 + ry))

    def xy(self) -> tuple[slice, slice]:
        return slice(self.x0, self.x1), slice(self.y0, self.y1)


@dataclass
class _Window:
    """The selective belief: exact values in ``box`` (every heading), one floor value elsewhere.

    values: ndarray (ntheta, box width, box height) float64, the belief in the box; floor: the
    belief of every occupiable cell outside it; values.sum() + floor * (occupiable cells
    outside) == 1. cover: the part of the box that holds all but SELECTIVE_COVER of the mass.
    """

    box: _Box
    values: np.ndarray
    floor: float
    cover: _Box


class _NumbaBelief:
    """The belief as scale * buf, buf ndarray (ntheta, nx, ny) float64, zero where blocked.

    Theta-major so that every kernel streams whole rows; the table is stored the same way,
    (ntheta, nx, ny, 8 * n_words) uint8 bins, a cell's sonars read as n_words 64-bit words
    (a ring that is not a multiple of eight is padded with factor-1 columns). A predict is only
    recorded; the next correct (or anything that needs the belief) runs it, fused with the
    correct in one pass.

    Selective updates (Fox, Burgard and Thrun 1999): once all but SELECTIVE_ENTER of the mass
    sits in a box of at most SELECTIVE_MAX_AREA of the map, the belief is held as a _Window,
    and an update computes only that box grown by the motion kernel's reach; the rest of the
    map is one floor value, moved by the jump term and scaled by the reading's mean
    likelihood over a fixed sample of cells outside the box. When the floor holds more than
    SELECTIVE_FLOOR_MAX of the mass after a correct (the reading fits the box badly: a kidnap,
    an ambiguous place), or the box outgrows its limit, that update is redone in full; and
    every SELECTIVE_FULL_EVERY-th update is full anyway, so that another place that fits the
    readings better shows up (the floor alone cannot grow a second mode). In the
    box, only the heading slices holding mass above the floor, and those the motion moves it
    into, are computed; the others are floor too.
    """

    def __init__(self, grid: PoseGrid, bins: np.ndarray, free: np.ndarray, n_free: int,
                 threads: int | None, selective: bool):
        self._grid = grid
        self._n_sonars = bins.shape[-1]
        width = -(-self._n_sonars // 8) * 8
        if width != self._n_sonars:
            padded = np.zeros(bins.shape[:3] + (width,), dtype=np.uint8)
            padded[..., :self._n_sonars] = bins
            bins = padded
        self._bins = np.ascontiguousarray(bins)
        self._words = self._bins.view(np.uint64)
        self._free = free
        self._freef = np.ascontiguousarray(free, dtype=np.float64)
        self._n_free = n_free
        self._buf = np.zeros((grid.ntheta, grid.nx, grid.ny))
        self._out = np.zeros_like(self._buf)
        self._margs = np.zeros((3, grid.nx, grid.ny))
        self._scale = 1.0
        self._lost = 0.0
        self._pending: MotionKernels | None = None
        # chunks of x rows; with auto, they run on one thread or on several, whichever was
        # faster lately (the same arithmetic per cell, and the sums are taken afterwards)
        self._auto = threads is None and grid.size >= _PARALLEL_MIN_CELLS
        chunks = (_AUTO_CHUNKS if self._auto else 1) if threads is None else int(threads)
        self.chunks = max(1, min(chunks, grid.nx))
        self._timer = _KernelTimer() if self._auto and self.chunks > 1 else None
        self._scratch = _Scratch(self.chunks, grid.ntheta, grid.ny)
        self._identity = MotionKernels.identity(grid)
        self._ones = np.ones((width, 256))
        self._all_slices = np.ones(grid.ntheta, dtype=np.bool_)
        self.selective = selective
        self._win: _Window | None = None
        self._since_full = 0
        #: updates done selectively and in full since construction
        self.selective_updates = 0
        self.full_updates = 0
        if selective:
            # cells where the floor's mean likelihood is measured: a fixed uniform sample
            rng = np.random.default_rng(0)
            fx, fy = np.nonzero(free)
            pick = rng.integers(0, len(fx), _FLOOR_SAMPLES)
            self._sample_x, self._sample_y = fx[pick], fy[pick]
            self._sample_t = rng.integers(0, grid.ntheta, _FLOOR_SAMPLES)
            self._sample_bins = self._bins[self._sample_t, self._sample_x, self._sample_y, :self._n_sonars]
            self._free_cumsum = np.zeros((grid.nx + 1, grid.ny + 1), dtype=np.int64)
            self._free_cumsum[1:, 1:] = free.astype(np.int64).cumsum(0).cumsum(1)

    # -- the public operations ---------------------------------------------------------------

    def set_product(self, b_xy: np.ndarray, b_theta: np.ndarray) -> None:
        """The belief b_xy[ix, iy] * b_theta[itheta], written slice by slice."""
        for k, w in enumerate(b_theta):
            np.multiply(b_xy, w, out=self._buf[k])
        self._scale = 1.0
        self._lost = 0.0
        self._pending = None
        self._win = None

    def belief(self) -> np.ndarray:
        self._flush_pending()
        out = np.empty(self._grid.shape)
        if self._win is None:
            _to_public(self._buf, self._scale, out)
        else:
            w = self._win
            out[:] = (w.floor * self._freef)[:, :, None]
            xs, ys = w.box.xy()
            out[xs, ys, :] = w.values.transpose(1, 2, 0)
        return out

    def values(self, ix: np.ndarray, iy: np.ndarray, it: np.ndarray) -> np.ndarray:
        """The belief on the cells np.ix_(ix, iy, it): ndarray (len(ix), len(iy), len(it)),
        read from the internal layout without copying the rest."""
        self._flush_pending()
        if self._win is None:
            return self._buf[np.ix_(it, ix, iy)].transpose(1, 2, 0) * self._scale
        w = self._win
        out = np.broadcast_to((w.floor * self._freef[np.ix_(ix, iy)])[:, :, None],
                              (len(ix), len(iy), len(it))).copy()
        inx = (ix >= w.box.x0) & (ix < w.box.x1)
        iny = (iy >= w.box.y0) & (iy < w.box.y1)
        if inx.any() and iny.any():
            sub = w.values[np.ix_(it, ix[inx] - w.box.x0, iy[iny] - w.box.y0)].transpose(1, 2, 0)
            out[np.ix_(np.flatnonzero(inx), np.flatnonzero(iny))] = sub
        return out

    def predict(self, kernels: MotionKernels) -> None:
        self._flush_pending()
        self._pending = kernels

    def correct(self, factors: np.ndarray) -> _Sums:
        factors = self._padded(factors)
        kernels, self._pending = self._pending, None
        if self._win is not None and self._since_full < SELECTIVE_FULL_EVERY - 1:
            sums = self._selective_update(kernels or self._identity, factors)
            if sums is not None:
                self.selective_updates += 1
                self._since_full += 1
                return sums
        self._materialise()
        self._since_full = 0
        self.full_updates += 1
        if kernels is not None:
            kept, total, evid = self._run(kernels, factors, True)
            self._lost = 1.0 - kept
            if not total > _FLUSH:
                self._start_over()
                kernels = None
        if kernels is None:
            kernels = self._identity
            _, total, evid = self._run(kernels, factors, True)
        lost, self._lost = self._lost, 0.0
        evidence = evid / total
        if evidence < DEGENERATE_EVIDENCE:
            # keep the prediction: run the motion alone
            self._run(kernels, self._ones, False)
            self._swap(total)
            return _Sums(True, evidence, lost)
        self._swap(evid)
        if self.selective:
            self._maybe_enter()
        return _Sums(False, evidence, lost)

    def log_evidence(self, log_lut: np.ndarray, observed: np.ndarray) -> float:
        self._materialise()
        tq = self._bins[..., :self._n_sonars]
        return _log_evidence(tq, self._buf * self._scale, log_lut, observed)

    def likelihood(self, factors: np.ndarray) -> np.ndarray:
        out = np.empty(self._grid.shape)
        _likelihood_public(self._words, self._padded(factors), self._freef, out)
        return out

    def argmax(self) -> tuple[int, int, int]:
        self._flush_pending()
        w = self._win
        if w is not None and w.values.max() > w.floor:
            ix, iy, ith = _argmax_public(w.values)
            return int(ix) + w.box.x0, int(iy) + w.box.y0, int(ith)
        self._materialise()
        ix, iy, ith = _argmax_public(self._buf)
        return int(ix), int(iy), int(ith)

    # -- the full update -----------------------------------------------------------------------

    def _padded(self, factors: np.ndarray) -> np.ndarray:
        if factors.shape[0] == self._ones.shape[0]:
            return factors
        out = self._ones.copy()
        out[:factors.shape[0]] = factors
        return out

    def _flush_pending(self) -> None:
        """Run a recorded predict on its own (in full)."""
        if self._pending is None:
            return
        self._materialise()
        kernels, self._pending = self._pending, None
        kept, total, _ = self._run(kernels, self._ones, False)
        self._lost = 1.0 - kept
        if total > _FLUSH:
            self._swap(total)
        else:
            self._start_over()

    def _start_over(self) -> None:
        """Everything moved into walls and nothing may jump: the uniform belief."""
        self._buf[:] = self._freef[None, :, :]
        self._scale = 1.0 / self._n_free
        self._win = None

    def _run(self, k: MotionKernels, factors: np.ndarray, use_factors: bool) -> tuple[float, float, float]:
        """One pass from buf into out: (mass kept on the map, sum of the prediction,
        sum of prediction * likelihood), for a normalised buf."""
        eps = k.jump_probability
        parallel = self.chunks > 1 if self._timer is None else self._timer.choose_parallel()
        kernel = _fused_update_parallel if parallel else _fused_update_serial
        t0 = time.perf_counter()
        kernel(self._buf, k.x_base, k.x_weights * self._scale, k.y_base, k.y_weights,
               k.theta_base, k.theta_weights, 1.0 - eps, eps / self._n_free, self._freef,
               self._words, factors, use_factors, self._all_slices, 0.0, self._all_slices, self._out,
               self._margs, *self._scratch.arrays(self.chunks))
        if self._timer is not None and use_factors:
            self._timer.record(parallel, time.perf_counter() - t0)
        kept, total, evid = (float(v) for v in self._margs.sum(axis=(1, 2)))
        return kept, total, evid

    def _swap(self, total: float) -> None:
        self._buf, self._out = self._out, self._buf
        self._scale = 1.0 / total

    # -- the selective update ------------------------------------------------------------------

    def _free_cells(self, box: _Box) -> int:
        """Occupiable (x, y) cells in ``box``."""
        c = self._free_cumsum
        return int(c[box.x1, box.y1] - c[box.x0, box.y1] - c[box.x1, box.y0] + c[box.x0, box.y0])

    def _max_area(self) -> int:
        return int(SELECTIVE_MAX_AREA * self._grid.nx * self._grid.ny)

    def _maybe_enter(self) -> None:
        """After a full update: hold the belief as a window if its mass is concentrated."""
        g = self._grid
        marg = self._margs[2] * self._scale  # the posterior's (x, y) marginal
        box = _cover_box(marg, SELECTIVE_ENTER, _ENTER_BLOCK)
        if box is None or box.grown(_ENTER_MARGIN, _ENTER_MARGIN, g.nx, g.ny).area > self._max_area():
            return
        box = box.grown(_ENTER_MARGIN, _ENTER_MARGIN, g.nx, g.ny)
        xs, ys = box.xy()
        values = self._buf[:, xs, ys] * self._scale
        # the floor is the mass outside the box, summed there: one minus the mass inside would
        # leave a rounding residue (1e-16) where there is none, which the next readings'
        # likelihood ratios between the window and the floor can grow by orders of magnitude
        marg[xs, ys] = 0.0
        n_out = self._n_free - self._free_cells(box) * g.ntheta
        floor = float(marg.sum()) / n_out if n_out > 0 else 0.0
        self._win = _Window(box, values, floor, box)

    def _materialise(self) -> None:
        """Leave the selective belief: write the window and the floor into the full buffer."""
        w, self._win = self._win, None
        if w is None:
            return
        self._buf[:] = w.floor * self._freef[None, :, :]
        xs, ys = w.box.xy()
        self._buf[:, xs, ys] = w.values
        self._scale = 1.0

    def _selective_update(self, k: MotionKernels, factors: np.ndarray) -> _Sums | None:
        """One predict + correct on the window; None when it must be done in full instead."""
        g = self._grid
        w = self._win
        # the heading slices that hold the window's mass, and how far they move it each way
        # (above the floor: slices the window holds at the floor value are the floor's)
        per_slice = w.values.sum(axis=(1, 2)) - w.floor * self._free_cells(w.box)
        active = per_slice > SELECTIVE_COVER / g.ntheta
        if not active.any():
            return None
        # the slices the active ones move mass into; the others stay at the floor
        out_active = np.zeros(g.ntheta, dtype=np.bool_)
        taps = np.flatnonzero(k.theta_weights)
        out_active[(np.flatnonzero(active)[:, None] + (k.theta_base + taps)[None, :]) % g.ntheta] = True
        (xlo, xhi), (ylo, yhi) = _reach(k.x_base, k.x_weights, active), _reach(k.y_base, k.y_weights, active)
        # the cells the covered mass can reach are computed exactly; to compute them the kernel
        # reads the cells they take mass from, where the belief is the window's or the floor
        # (the floor outside that is moved only as far as the active slices move: a band of
        # cells of the other slices at the box's edge misses at most the floor's inflow)
        c = w.cover
        box = _Box(max(0, c.x0 - xlo), min(g.nx, c.x1 + xhi), max(0, c.y0 - ylo), min(g.ny, c.y1 + yhi))
        src_box = _Box(max(0, box.x0 - xhi), min(g.nx, box.x1 + xlo), max(0, box.y0 - yhi), min(g.ny, box.y1 + ylo))
        if src_box.area > self._max_area():
            return None
        xs, ys = src_box.xy()
        free = np.ascontiguousarray(self._freef[xs, ys])
        src = np.empty((g.ntheta,) + free.shape)
        src[:] = (w.floor * free)[None]
        ox, oy = max(w.box.x0, src_box.x0), max(w.box.y0, src_box.y0)
        ex, ey = min(w.box.x1, src_box.x1), min(w.box.y1, src_box.y1)
        if ox < ex and oy < ey:
            src[:, ox - src_box.x0:ex - src_box.x0, oy - src_box.y0:ey - src_box.y0] = \
                w.values[:, ox - w.box.x0:ex - w.box.x0, oy - w.box.y0:ey - w.box.y0]
        words = np.ascontiguousarray(self._words[:, xs, ys])
        out = np.empty_like(src)
        margs = np.zeros((3,) + free.shape)
        eps = k.jump_probability
        keep, jump = 1.0 - eps, eps / self._n_free
        _fused_update_serial(src, k.x_base, k.x_weights, k.y_base, k.y_weights, k.theta_base,
                             k.theta_weights, keep, jump, free, words, factors, True, active, w.floor,
                             out_active, out, margs, *self._scratch.arrays(1))
        cx0, cx1 = box.x0 - src_box.x0, box.x1 - src_box.x0
        cy0, cy1 = box.y0 - src_box.y0, box.y1 - src_box.y0
        kept_in, total_in, evid_in = (float(v) for v in margs[:, cx0:cx1, cy0:cy1].sum(axis=(1, 2)))
        n_out = self._n_free - self._free_cells(box) * int(out_active.sum())
        floor_pred = keep * w.floor + jump
        floor_post = floor_pred * self._mean_likelihood_outside(factors, box, out_active)
        total = total_in + floor_pred * n_out
        evid = evid_in + floor_post * n_out
        evidence = evid / total if total > 0 else 0.0
        if not evidence >= DEGENERATE_EVIDENCE or floor_post * n_out > SELECTIVE_FLOOR_MAX * evid:
            return None
        marg = margs[2, cx0:cx1, cy0:cy1] / evid
        cover = _cover_box(marg, SELECTIVE_COVER, 1)
        if cover is None:
            return None
        cover = _Box(cover.x0 + box.x0, cover.x1 + box.x0, cover.y0 + box.y0, cover.y1 + box.y0)
        values = out[:, cx0:cx1, cy0:cy1]
        values[~out_active] = floor_post * free[cx0:cx1, cy0:cy1]
        values *= 1.0 / evid
        self._win = _Window(box, values, floor_post / evid, cover)
        return _Sums(False, evidence, 1.0 - (kept_in + w.floor * n_out))

    def _mean_likelihood_outside(self, factors: np.ndarray, box: _Box, slices: np.ndarray) -> float:
        """The reading's mean likelihood over the sample cells outside ``box`` and its ``slices``."""
        return _sample_mean_likelihood(self._sample_x, self._sample_y, self._sample_t, self._sample_bins, factors,
                                       box.x0, box.x1, box.y0, box.y1, slices)


@numba.njit(cache=True)
def _sample_mean_likelihood(sx, sy, st, bins, factors, x0, x1, y0, y1, slices):
    """The mean over the sample cells (sx, sy, st), bins (n, n_sonars), that are not inside
    [x0, x1) x [y0, y1) on one of the ``slices``, of prod_k factors[k, bins[i, k]]; 0 if none."""
    total, count = 0.0, 0
    for i in range(sx.shape[0]):
        if x0 <= sx[i] < x1 and y0 <= sy[i] < y1 and slices[st[i]]:
            continue
        p = 1.0
        for k in range(bins.shape[1]):
            p *= factors[k, bins[i, k]]
        total += p
        count += 1
    return total / count if count else 0.0


#: selective updates: the mass left out of the window when it is made, the floor's largest
#: share before a full update takes over, the window's largest share of the map's (x, y)
#: cells, the mass a window's cover may leave out
SELECTIVE_ENTER = 1e-6
SELECTIVE_FLOOR_MAX = 2e-3
SELECTIVE_MAX_AREA = 0.25
SELECTIVE_COVER = 1e-6
#: every this many updates one is full, even while the window holds the mass: a place outside
#: it that explains the readings better (an ambiguous building's other room) grows there, and
#: the window is not made again while that place holds more than SELECTIVE_ENTER
SELECTIVE_FULL_EVERY = 4
#: grids of at least this many cells update selectively by default
SELECTIVE_MIN_CELLS = 1_000_000
# cells whose likelihood stands for the floor's
_FLOOR_SAMPLES = 4096
# the window is found on blocks of this many (x, y) cells each way, and grown by this margin
_ENTER_BLOCK = 2
_ENTER_MARGIN = 2


@numba.njit(cache=True)
def _reach(base, weights, slices):
    """How far (cells, >= 0) per-slice 1-D kernels move mass of the chosen ``slices`` (bool
    (ntheta,)) towards lower and towards higher indices."""
    lo, hi = 0, 0
    for s in range(slices.shape[0]):
        if not slices[s]:
            continue
        first, last = -1, -1
        for j in range(weights.shape[1]):
            if weights[s, j] != 0.0:
                first = j if first < 0 else first
                last = j
        if first >= 0:
            lo = max(lo, -(base[s] + first))
            hi = max(hi, base[s] + last)
    return lo, hi


def _cover_box(marg: np.ndarray, leave_out: float, block: int) -> _Box | None:
    """The bounding box (in cells) of blocks of block x block cells of ``marg`` (nx, ny), mass
    per cell, that hold all but at most ``leave_out`` of its mass: those whose mass is at least
    a power of two, the largest at which the blocks below it hold at most ``leave_out`` (so at
    most twice the fewest blocks' smallest mass); None if it is empty."""
    nx, ny = marg.shape
    if block > 1:
        bx, by = -(-nx // block), -(-ny // block)
        padded = np.zeros((bx * block, by * block))
        padded[:nx, :ny] = marg
        coarse = padded.reshape(bx, block, by, block).sum(axis=(1, 3))
    else:
        coarse = marg
    coarse = np.ascontiguousarray(coarse)
    found, x0, x1, y0, y1 = _cover_bounds(coarse, coarse.view(np.int64), leave_out)
    if not found:
        return None
    return _Box(x0 * block, min(nx, x1 * block), y0 * block, min(ny, y1 * block))


@numba.njit(cache=True)
def _cover_bounds(mass, bits, leave_out):
    """_cover_box's blocks, one pass to sum the mass under each binary exponent (bits: mass's
    float64 bits) and one to bound the blocks at or above the cut: (found, x0, x1, y0, y1)."""
    per_exponent = np.zeros(2048)
    nx, ny = mass.shape
    top = -1
    for i in range(nx):
        for j in range(ny):
            if mass[i, j] > 0.0:
                e = (bits[i, j] >> 52) & 2047
                per_exponent[e] += mass[i, j]
                top = max(top, e)
    if top < 0:
        return False, 0, 0, 0, 0
    cut, dropped = 0, 0.0
    while cut < top and dropped + per_exponent[cut] <= leave_out:
        dropped += per_exponent[cut]
        cut += 1
    x0, x1, y0, y1 = nx, 0, ny, 0
    for i in range(nx):
        for j in range(ny):
            if mass[i, j] > 0.0 and ((bits[i, j] >> 52) & 2047) >= cut:
                x0, x1, y0, y1 = min(x0, i), max(x1, i + 1), min(y0, j), max(y1, j + 1)
    return True, x0, x1, y0, y1


class _Scratch:
    """The fused kernel's scratch, per chunk of rows: the xy-moved rows of every heading slice
    for the current x row, an x-moved row (with a row of zeros either side, for the y taps to
    read past its ends), a theta sum row and a likelihood row; allocated once."""

    def __init__(self, chunks: int, ntheta: int, ny: int):
        self.moved = np.zeros((chunks, ntheta, ny))
        self.xrow = np.zeros((chunks, 3 * ny))
        self.acc = np.zeros((chunks, ny))
        self.prow = np.zeros((chunks, ny))

    def arrays(self, chunks: int) -> tuple[np.ndarray, ...]:
        return self.moved[:chunks], self.xrow[:chunks], self.acc[:chunks], self.prow[:chunks]


class _KernelTimer:
    """Picks serial or parallel runs of the fused kernel by the median of recent timings."""

    KEEP = 9          # timings remembered per way
    EXPLORE = 16      # every this many runs, time the other way again

    def __init__(self):
        self.times: dict[bool, deque] = {False: deque(maxlen=self.KEEP), True: deque(maxlen=self.KEEP)}
        self.runs = 0
        self.parallel_runs = 0

    def choose_parallel(self) -> bool:
        self.runs += 1
        for parallel in (True, False):
            if len(self.times[parallel]) < 3:
                return self._count(parallel)
        best = min(self.times, key=lambda p: float(np.median(self.times[p])))
        return self._count(not best if self.runs % self.EXPLORE == 0 else best)

    def record(self, parallel: bool, seconds: float) -> None:
        self.times[parallel].append(seconds)

    def _count(self, parallel: bool) -> bool:
        self.parallel_runs += parallel
        return parallel


def _fused_update(buf, x_base, x_weights, y_base, y_weights, t_base, t_weights, keep, jump,
                  freef, words, factors, use_factors, src_active, floor, out_active, out, margs,
                  moved, xrow, acc, prow):
    """One predict (x, y, then theta kernels; mask; jump mixing) times the reading's likelihood.

    buf, out: (nt, nx, ny) float64; x/y kernels per source slice; freef (nx, ny) 0/1; words
    (nt, nx, ny, nw) uint64, a cell's bins eight to a word; factors (8 nw, 256). Writes out[k]
    = (keep*t + jump*free) * prod factors (or without the factors), t the moved belief masked,
    for the output slices k with out_active[k] (the others are left as they are), and the
    (x, y) marginals over those slices: margs[0] = sum t, margs[1] = sum (keep*t + jump*free),
    margs[2] = sum out. Source slices without src_active[s] are taken as ``floor`` in every
    cell, moved or not (the selective update's floor). The rows of x are split into chunks,
    one per scratch row of moved (chunks, nt, ny), xrow (chunks, 3 ny), acc and prow (chunks,
    ny), rows at least ny long (the filter's, for a selective update's smaller box); for each
    x row, the xy-moved rows of every heading slice are made once, in cache, and the theta
    kernel reads them there. Each axis's taps are summed four to a pass (_tap_sum).
    """
    nt, nx, ny = buf.shape
    nw = words.shape[3]
    flat = factors.ravel()
    kx = x_weights.shape[1]
    ky = y_weights.shape[1]
    kt = t_weights.shape[0]
    nchunks = moved.shape[0]
    n_out = 0
    for k in range(nt):
        n_out += out_active[k]
    for c in numba.prange(nchunks):
        i0 = c * nx // nchunks
        i1 = (c + 1) * nx // nchunks
        mv = moved[c]  # rows as long as the filter's, of which this call uses ny
        row = mv.shape[1]
        mv_flat = mv.reshape(nt * row)
        # the x-moved row in the middle third, zeros either side: the y taps read it shifted
        xr = xrow[c, :3 * ny]
        xr[:] = 0.0
        xr_row = xr[ny:2 * ny]
        ac = acc[c, :ny]
        pr = prow[c, :ny]
        starts = np.empty(max(kx, ky, kt), dtype=np.int64)
        taps = np.empty(max(kx, ky, kt))
        for ix in range(i0, i1):
            for s in range(nt):
                dst = mv[s, :ny]
                if not src_active[s]:
                    for iy in range(ny):
                        dst[iy] = floor
                    continue
                # x: mass at row i lands in row i + d, so this row takes row ix - d
                n = 0
                for a in range(kx):
                    w = x_weights[s, a]
                    src = ix - x_base[s] - a
                    if w != 0.0 and 0 <= src < nx:
                        starts[n] = src * ny
                        taps[n] = w
                        n += 1
                if n == 0:
                    for iy in range(ny):
                        dst[iy] = 0.0
                    continue
                _tap_sum(xr_row, buf[s].reshape(nx * ny), starts, taps, n)
                # y: within the row, mass at iy lands in iy + d; what moves off the row's
                # ends is read from the zeros beside it
                n = 0
                for b in range(ky):
                    w = y_weights[s, b]
                    d = y_base[s] + b
                    if w != 0.0 and -ny < d < ny:
                        starts[n] = ny - d
                        taps[n] = w
                        n += 1
                if n == 0:
                    for iy in range(ny):
                        dst[iy] = 0.0
                    continue
                _tap_sum(dst, xr, starts, taps, n)
            fv = freef[ix]
            m0 = margs[0, ix]
            m1 = margs[1, ix]
            m2 = margs[2, ix]
            for iy in range(ny):
                m0[iy] = 0.0
                m2[iy] = 0.0
            for k in range(nt):
                if not out_active[k]:
                    continue
                # theta: mass at slice s lands in s + t_base + j (taps of weight 0 skipped)
                n = 0
                for j in range(kt):
                    w = t_weights[j]
                    if w != 0.0:
                        starts[n] = ((k - t_base - j) % nt) * row
                        taps[n] = w
                        n += 1
                if n == 0:
                    for iy in range(ny):
                        ac[iy] = 0.0
                else:
                    _tap_sum(ac, mv_flat, starts, taps, n)
                # the likelihood: a cell's bins as words of eight sonars, looked up in one flat
                # factor table (sonar i's 256 at 256 i: one base pointer), two words to a pass
                # where there are two (a 16-sonar ring), the ring of eight in a loop of its own
                # (compiled as tightly as when it was the only one); blocked cells too: their
                # bins are valid indices and _finish_row zeroes them (a branch to skip them cost
                # a tenth of the look-ups)
                if use_factors and nw == 1:
                    qa = words[k, ix, :, 0]
                    for iy in range(ny):
                        pr[iy] = _word_likelihood(flat, 0, qa[iy])
                elif use_factors:
                    for n in range(0, nw, 2):
                        qa = words[k, ix, :, n]
                        oa = 2048 * n
                        if n + 1 < nw:
                            qb = words[k, ix, :, n + 1]
                            if n == 0:
                                for iy in range(ny):
                                    pr[iy] = _word_likelihood(flat, oa, qa[iy]) * _word_likelihood(flat, oa + 2048, qb[iy])
                            else:
                                for iy in range(ny):
                                    pr[iy] *= _word_likelihood(flat, oa, qa[iy]) * _word_likelihood(flat, oa + 2048, qb[iy])
                        elif n == 0:
                            for iy in range(ny):
                                pr[iy] = _word_likelihood(flat, oa, qa[iy])
                        else:
                            for iy in range(ny):
                                pr[iy] *= _word_likelihood(flat, oa, qa[iy])
                _finish_row(out[k, ix], m0, m2, ac, fv, pr, keep, jump, use_factors)
            # the prediction's sum follows from t's: keep * t + jump * free on each slice
            for iy in range(ny):
                m1[iy] = keep * m0[iy] + (jump * n_out) * fv[iy]


@numba.njit(fastmath={"contract"}, cache=True, inline="always")
def _word_likelihood(flat, o, q):
    """The product of the factors of the eight sonars whose bins are the bytes of q, sonar j's
    factors at flat[o + 256 j:]."""
    return ((flat[o + (q & 255)] * flat[o + 256 + ((q >> 8) & 255)])
            * (flat[o + 512 + ((q >> 16) & 255)] * flat[o + 768 + ((q >> 24) & 255)])) * (
        (flat[o + 1024 + ((q >> 32) & 255)] * flat[o + 1280 + ((q >> 40) & 255)])
        * (flat[o + 1536 + ((q >> 48) & 255)] * flat[o + 1792 + (q >> 56)]))


@numba.njit(fastmath={"contract"}, cache=True, inline="always")
def _tap_sum(dst, src, starts, w, n):
    """dst = sum over t < n (n >= 1) of w[t] * src[starts[t]:starts[t] + len(dst)], src 1-D:
    the taps four at a time, one pass over dst for each four rather than one for each tap."""
    m = dst.shape[0]
    for t in range(0, n, 4):
        a = src[starts[t]:starts[t] + m]
        wa = w[t]
        left = n - t
        if left >= 4:
            b, c, d = src[starts[t + 1]:starts[t + 1] + m], src[starts[t + 2]:starts[t + 2] + m], \
                src[starts[t + 3]:starts[t + 3] + m]
            wb, wc, wd = w[t + 1], w[t + 2], w[t + 3]
            if t == 0:
                for i in range(m):
                    dst[i] = (wa * a[i] + wb * b[i]) + (wc * c[i] + wd * d[i])
            else:
                for i in range(m):
                    dst[i] += (wa * a[i] + wb * b[i]) + (wc * c[i] + wd * d[i])
        elif left == 3:
            b, c = src[starts[t + 1]:starts[t + 1] + m], src[starts[t + 2]:starts[t + 2] + m]
            wb, wc = w[t + 1], w[t + 2]
            if t == 0:
                for i in range(m):
                    dst[i] = (wa * a[i] + wb * b[i]) + wc * c[i]
            else:
                for i in range(m):
                    dst[i] += (wa * a[i] + wb * b[i]) + wc * c[i]
        elif left == 2:
            b = src[starts[t + 1]:starts[t + 1] + m]
            wb = w[t + 1]
            if t == 0:
                for i in range(m):
                    dst[i] = wa * a[i] + wb * b[i]
            else:
                for i in range(m):
                    dst[i] += wa * a[i] + wb * b[i]
        elif t == 0:
            for i in range(m):
                dst[i] = wa * a[i]
        else:
            for i in range(m):
                dst[i] += wa * a[i]


@numba.njit(fastmath={"contract"}, cache=True, inline="always")
def _finish_row(ov, m0, m2, ac, fv, pr, keep, jump, use_factors):
    """ov = (keep * t + jump) * free (* likelihood), t = ac * free, tiny values flushed;
    m0 += t, m2 += ov."""
    if use_factors:
        for iy in range(ov.shape[0]):
            t = ac[iy] * fv[iy]
            v = (keep * t + jump * fv[iy]) * pr[iy]
            v = v if v >= 1e-300 else 0.0
            ov[iy] = v
            m0[iy] += t
            m2[iy] += v
    else:
        for iy in range(ov.shape[0]):
            t = ac[iy] * fv[iy]
            v = keep * t + jump * fv[iy]
            v = v if v >= 1e-300 else 0.0
            ov[iy] = v
            m0[iy] += t
            m2[iy] += v


def _renamed(func, name: str):
    """A copy of ``func`` under another name: numba's on-disk cache is keyed by the function's
    name, so a serial and a parallel compilation of one function would overwrite each other."""
    copy = types.FunctionType(func.__code__.replace(co_name=name, co_qualname=name), func.__globals__, name)
    copy.__qualname__ = name
    return copy


_fused_update_serial = numba.njit(fastmath={"contract"}, cache=True)(_fused_update)
_fused_update_parallel = numba.njit(fastmath={"contract"}, cache=True, parallel=True)(
    _renamed(_fused_update, "_fused_update_parallel"))


@numba.njit(cache=True)
def _to_public(buf, scale, out):
    """out[ix, iy, k] = scale * buf[k, ix, iy] (rows of buf read whole, out written in L2)."""
    nt, nx, ny = buf.shape
    for ix in range(nx):
        for k in range(nt):
            row = buf[k, ix]
            for iy in range(ny):
                out[ix, iy, k] = scale * row[iy]


@numba.njit(cache=True)
def _likelihood_public(words, factors, freef, out):
    """out[ix, iy, k] = free * prod_i factors[i, bin i of cell (k, ix, iy)], words (nt, nx, ny, nw)."""
    nt, nx, ny, nw = words.shape
    for ix in range(nx):
        fv = freef[ix]
        for k in range(nt):
            qv = words[k, ix]
            for iy in range(ny):
                p = fv[iy]
                for n in range(nw):
                    q = qv[iy, n]
                    for j in range(8):
                        p *= factors[8 * n + j, (q >> (8 * j)) & 255]
                out[ix, iy, k] = p


@numba.njit(cache=True)
def _argmax_public(buf):
    """The first maximum of buf (nt, nx, ny) in [ix, iy, k] order."""
    m = buf.max()
    nt, nx, ny = buf.shape
    for ix in range(nx):
        for iy in range(ny):
            for k in range(nt):
                if buf[k, ix, iy] == m:
                    return ix, iy, k
    return 0, 0, 0
