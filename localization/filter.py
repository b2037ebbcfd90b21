"""The grid Bayes filter over poses: predict with odometry, correct with the eight sonars.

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
held until the next correct, and both run in one pass over memory) and ``backend="numpy"``,
a plain reference written for clarity, which the tests hold the fast one to.
"""

from __future__ import annotations

import math
import os
import time
import types
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from beliefbot.maps import Pose, wrap_angles

from .errors import LocalizationError
from .estimate import PoseEstimate, estimate
from .grid import PoseGrid
from .motion import MotionKernels, MotionModel
from .sensor import LAB_SENSOR, SensorModel, quantize_ranges, reading_factors

# GNU OpenMP (numba's threading layer here) spins at the end of a parallel region. When the
# scheduler puts its worker on the same core as the caller, the spin holds the worker off for
# a time slice: an update then takes 8 ms instead of 2.3 (measured on the 2-core machine this
# runs on). Waiting passively costs nothing measurable when the threads are on different cores
# and turns the bad case into serial speed. The OpenMP runtime reads this when it starts, at
# the first parallel numba call; this module is imported with the package, before any. A value
# the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: a correct whose evidence (relative to a perfect match everywhere) is below this is refused
DEGENERATE_EVIDENCE = 1e-150
#: posterior values below this (before normalising) are flushed to zero
_FLUSH = 1e-300
# grids smaller than this run single-threaded: starting threads costs more than it saves
_PARALLEL_MIN_CELLS = 200_000
# on larger grids the update is split into this many chunks of heading slices by default
_AUTO_CHUNKS = 2
# set_pose treats a zero spread as this (m, rad): the nearest cell takes everything
_TINY_SPREAD = 1e-9
# the fused kernel multiplies exactly this many factors per cell
_FAST_SONARS = 8
# zero padding on each side of a row of the fast layout [cells]: y shifts up to this are flat runs
_ROW_PAD = 8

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
    each cell (``expected_ranges``); it is quantised to 2 cm bins here. motion, sensor: the
    models (the lab's by default: sigma 0.5 m Gaussian sonars). backend: "numba" or "numpy".
    threads: for the numba backend, the number of chunks of heading slices an update is split
    into, each on its own thread. The default (None) splits grids of 200 000 cells or more in
    two and runs the chunks on two threads or one after the other on one, whichever the last
    updates found faster: on a machine shared with other work, one thread is often quicker.
    Either way the arithmetic is the same, so the result does not depend on the choice.
    """

    def __init__(self, grid: PoseGrid, table: np.ndarray, *, motion: MotionModel = LAB_MOTION,
                 sensor: SensorModel = LAB_SENSOR, backend: str = "numba",
                 threads: int | None = None):
        if backend not in BACKENDS:
            raise LocalizationError(f"filter backend {backend!r}; expected one of {', '.join(BACKENDS)}")
        if not isinstance(motion, MotionModel):
            raise LocalizationError(f"motion model {motion!r}; expected a MotionModel")
        if not isinstance(sensor, SensorModel):
            raise LocalizationError(f"sensor model {sensor!r}; expected a SensorModel")
        geometry = grid.geometry
        n_sonars = geometry.n_sonars
        table = np.asarray(table)
        if table.shape != grid.shape + (n_sonars,):
            raise LocalizationError(f"expected-range table of shape {table.shape}; the grid "
                                    f"{grid!r} needs {grid.shape + (n_sonars,)}")
        if not np.issubdtype(table.dtype, np.floating) or not np.all(np.isfinite(table)) or table.min() < 0:
            raise LocalizationError("expected-range table: expected finite non-negative float ranges [m]")
        sensor.check_sonars(n_sonars, source=f"sensor model {sensor.model}")
        self.grid = grid
        self.motion = motion
        self.sensor = sensor
        self.backend = backend
        self._max_range = float(geometry.max_range)
        self._log_lut = sensor.log_lut(n_sonars, self._max_range)
        self._free = np.ascontiguousarray(grid.free)
        self._n_free = int(self._free.sum()) * grid.ntheta
        if self._n_free == 0:
            raise LocalizationError(f"{grid!r}: no cell of the grid can hold the robot")
        quantised = quantize_ranges(table, self._max_range)
        if backend == "numba":
            if threads is not None and not (isinstance(threads, (int, np.integer)) and threads >= 1):
                raise LocalizationError(f"threads={threads!r}: expected a positive integer or None")
            self._impl = _NumbaBelief(grid, quantised, self._free, self._n_free, threads)
            #: chunks an update is split into, each on its own thread when run in parallel
            self.threads = self._impl.chunks
        else:
            self._impl = _NumpyBelief(grid, quantised, self._free, self._n_free)
            self.threads = 1
        self._factors: np.ndarray | None = None
        self._log_peak = 0.0
        self.last_correction: Correction | None = None
        self.reset_uniform()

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
        b = np.broadcast_to(self._free[:, :, None], self.grid.shape) / self._n_free
        self._impl.set_belief(b)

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
        logw = -d2[:, :, None] / (2 * sxy ** 2) - (dth ** 2)[None, None, :] / (2 * sth ** 2)
        logw = np.where(self._free[:, :, None], logw, -np.inf)
        w = np.exp(logw - logw.max())
        self._impl.set_belief(w / w.sum())

    # -- the update ----------------------------------------------------------------------

    def predict(self, delta: Pose) -> None:
        """Move the belief by the odometry ``delta`` (``new_odom.relative_to(old_odom)``)."""
        self._impl.predict(self.motion.kernels(delta, self.grid))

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
        """The belief's mean and covariance over the neighbourhood of its mode (sub-cell)."""
        return estimate(self.belief, self.grid, self.best_indices())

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


class _NumpyBelief:
    """The reference backend: a normalised float64 belief in the public layout, eager updates."""

    def __init__(self, grid: PoseGrid, table_q: np.ndarray, free: np.ndarray, n_free: int):
        self._table_q = table_q
        self._free = free
        self._n_free = n_free
        self._b = np.zeros(grid.shape)
        self._lost = 0.0

    def set_belief(self, b: np.ndarray) -> None:
        self._b = np.array(b, dtype=np.float64)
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


# -- the fast backend: numba, theta-major layout, predict fused into the next correct ---------

class _NumbaBelief:
    """The belief as scale * buf, buf ndarray (ntheta, nx, ny + 2 pad) float64, zero where blocked.

    Theta-major so that every kernel streams whole (nx, ny) slices, and each row padded with
    zeros so that moving a slice is a few flat runs over memory; the table is stored the
    same way, (ntheta, nx, ny, 8) uint8 (fewer sonars are padded with factor-1 columns). A
    predict is only recorded; the next correct (or anything that needs the belief) runs it,
    fused with the correct in one pass.
    """

    def __init__(self, grid: PoseGrid, table_q: np.ndarray, free: np.ndarray, n_free: int,
                 threads: int | None):
        self._grid = grid
        self._n_sonars = table_q.shape[-1]
        if self._n_sonars > _FAST_SONARS:
            raise LocalizationError(f"the numba filter handles up to {_FAST_SONARS} sonars, the robot has "
                                    f"{self._n_sonars}; use backend='numpy'")
        tq = np.zeros((grid.ntheta, grid.nx, grid.ny, _FAST_SONARS), dtype=np.uint8)
        tq[..., :self._n_sonars] = table_q.transpose(2, 0, 1, 3)
        self._table_q = tq
        self._free = free
        self._freef = np.ascontiguousarray(free, dtype=np.float64)
        self._n_free = n_free
        self._pad = min(grid.ny, _ROW_PAD)
        self._buf = np.zeros((grid.ntheta, grid.nx, grid.ny + 2 * self._pad))
        self._out = np.zeros_like(self._buf)
        self._scale = 1.0
        self._lost = 0.0
        self._pending: MotionKernels | None = None
        # chunks of heading slices; with auto, they run on one thread or on several, whichever
        # was faster lately (same arithmetic, so the same result)
        self._auto = threads is None and grid.size >= _PARALLEL_MIN_CELLS
        chunks = (_AUTO_CHUNKS if self._auto else 1) if threads is None else int(threads)
        self.chunks = max(1, min(chunks, grid.ntheta))
        self._timer = _KernelTimer() if self._auto and self.chunks > 1 else None
        # the kernel's scratch, per chunk of slices: a ring of moved slices (grown to the widest
        # theta kernel seen), the x-moved slice and the theta sum
        slice_size = grid.nx * (grid.ny + 2 * self._pad)
        self._rings = np.zeros((self.chunks, 4, slice_size))
        self._moves = np.zeros((self.chunks, slice_size))
        self._accs = np.zeros((self.chunks, slice_size))
        self._identity = MotionKernels.identity(grid)
        self._ones = np.ones((_FAST_SONARS, 256))

    def set_belief(self, b: np.ndarray) -> None:
        self._interior(self._buf)[:] = np.asarray(b).transpose(2, 0, 1)
        self._scale = 1.0
        self._lost = 0.0
        self._pending = None

    def belief(self) -> np.ndarray:
        self._flush_pending()
        out = np.empty(self._grid.shape)
        _to_public(self._buf, self._pad, self._scale, out)
        return out

    def predict(self, kernels: MotionKernels) -> None:
        self._flush_pending()
        self._pending = kernels

    def correct(self, factors: np.ndarray) -> _Sums:
        factors = self._padded(factors)
        kernels, self._pending = self._pending, None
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
        return _Sums(False, evidence, lost)

    def log_evidence(self, log_lut: np.ndarray, observed: np.ndarray) -> float:
        tq = self._table_q[..., :self._n_sonars]
        return _log_evidence(tq, self._interior(self._buf) * self._scale, log_lut, observed)

    def likelihood(self, factors: np.ndarray) -> np.ndarray:
        out = np.empty(self._grid.shape)
        _likelihood_public(self._table_q, self._padded(factors), self._freef, out)
        return out

    def argmax(self) -> tuple[int, int, int]:
        self._flush_pending()
        ix, iy, ith = _argmax_public(self._buf, self._pad)
        return int(ix), int(iy), int(ith)

    def _padded(self, factors: np.ndarray) -> np.ndarray:
        if factors.shape[0] == self._ones.shape[0]:
            return factors
        out = self._ones.copy()
        out[:factors.shape[0]] = factors
        return out

    def _flush_pending(self) -> None:
        """Run a recorded predict on its own."""
        if self._pending is None:
            return
        kernels, self._pending = self._pending, None
        kept, total, _ = self._run(kernels, self._ones, False)
        self._lost = 1.0 - kept
        if total > _FLUSH:
            self._swap(total)
        else:
            self._start_over()

    def _start_over(self) -> None:
        """Everything moved into walls and nothing may jump: the uniform belief."""
        self._interior(self._buf)[:] = self._freef[None, :, :]
        self._scale = 1.0 / self._n_free

    def _run(self, k: MotionKernels, factors: np.ndarray, use_factors: bool) -> tuple[float, float, float]:
        """One pass from buf into out: (mass kept on the map, sum of the prediction,
        sum of prediction * likelihood), for a normalised buf."""
        sums = np.zeros((self.chunks, 3))
        eps = k.jump_probability
        kt = len(k.theta_weights)
        if self._rings.shape[1] < kt:
            self._rings = np.zeros((self.chunks, kt, self._rings.shape[2]))
        parallel = self.chunks > 1 if self._timer is None else self._timer.choose_parallel()
        kernel = _fused_update_parallel if parallel else _fused_update_serial
        t0 = time.perf_counter()
        kernel(self._buf, self._pad, k.x_base, k.x_weights * self._scale, k.y_base, k.y_weights,
               k.theta_base, k.theta_weights, 1.0 - eps, eps / self._n_free, self._freef,
               self._table_q, factors, use_factors, self._out, sums, self._rings, self._moves, self._accs)
        if self._timer is not None and use_factors:
            self._timer.record(parallel, time.perf_counter() - t0)
        kept, total, evid = (float(v) for v in sums.sum(axis=0))
        return kept, total, evid

    def _interior(self, buf: np.ndarray) -> np.ndarray:
        return buf[:, :, self._pad:self._pad + self._grid.ny]

    def _swap(self, total: float) -> None:
        self._buf, self._out = self._out, self._buf
        self._scale = 1.0 / total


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


def _fused_update(buf, pad, x_base, x_weights, y_base, y_weights, t_base, t_weights, keep, jump,
                  freef, table_q, factors, use_factors, out, sums, rings, moves, accs):
    """One predict (x, y, then theta kernels; mask; jump mixing) times the reading's likelihood.

    buf, out: (nt, nx, ny + 2*pad) float64, rows padded with zeros on both sides so that a
    shift is one flat run over a whole slice; x/y kernels per source slice; freef (nx, ny) 0/1;
    table_q (nt, nx, ny, 8) uint8; factors (8, 256). Writes the interior of out =
    (keep*t + jump*free) * prod factors (or without the factors), and per chunk of slices
    sums[c] = (sum t, sum (keep*t + jump*free), sum out). Each chunk keeps a ring of
    xy-moved source slices, so every source slice is moved once per chunk and the theta
    kernel reads them from cache. Scratch per chunk c: rings[c] (>= kt, nx * width),
    moves[c] and accs[c] (nx * width), allocated by the caller once.
    """
    nt, nx, width = buf.shape
    ny = width - 2 * pad
    n2p = nx * width
    kx = x_weights.shape[1]
    ky = y_weights.shape[1]
    kt = t_weights.shape[0]
    nchunks = sums.shape[0]
    buf2 = buf.reshape(nt, n2p)
    out2 = out.reshape(nt, n2p)
    # a cell's eight bins are one 64-bit word: one load, then shifts
    words = table_q.view(np.uint64).reshape(nt, nx, ny)
    f0, f1, f2, f3 = factors[0], factors[1], factors[2], factors[3]
    f4, f5, f6, f7 = factors[4], factors[5], factors[6], factors[7]
    for c in numba.prange(nchunks):
        k0 = c * nt // nchunks
        k1 = (c + 1) * nt // nchunks
        ring = rings[c]
        ring_tag = np.full(kt, -(1 << 40), dtype=np.int64)
        moved = moves[c]
        acc = accs[c]
        kept = 0.0
        total = 0.0
        evidence = 0.0
        for k in range(k0, k1):
            # the source slices this output slice needs: (k - t_base - j) for j < kt
            for j in range(kt):
                u = k - t_base - j          # unwrapped, so kt consecutive ones fill distinct slots
                slot = u % kt
                if ring_tag[slot] == u:
                    continue
                ring_tag[slot] = u
                s = u % nt
                src = buf2[s]
                # x: whole rows move by d, a flat run of d * width
                for i in range(n2p):
                    moved[i] = 0.0
                for jj in range(kx):
                    w = x_weights[s, jj]
                    d = x_base[s] + jj
                    if w == 0.0 or d >= nx or d <= -nx:
                        continue
                    lo = max(0, d) * width
                    hi = min(nx, nx + d) * width
                    mv = moved[lo:hi]
                    sv = src[lo - d * width:hi - d * width]
                    for i in range(hi - lo):
                        mv[i] += w * sv[i]
                # y: a flat run too while the shift stays inside the zero padding
                dst = ring[slot]
                for i in range(n2p):
                    dst[i] = 0.0
                for jj in range(ky):
                    w = y_weights[s, jj]
                    d = y_base[s] + jj
                    if w == 0.0 or d >= ny or d <= -ny:
                        continue
                    if -pad <= d <= pad:
                        lo = max(0, d)
                        hi = n2p + min(0, d)
                        dv = dst[lo:hi]
                        sv = moved[lo - d:hi - d]
                        for i in range(hi - lo):
                            dv[i] += w * sv[i]
                    else:
                        for ix in range(nx):
                            row = ix * width + pad
                            lo = max(0, d)
                            hi = ny + min(0, d)
                            dv = dst[row + lo:row + hi]
                            sv = moved[row + lo - d:row + hi - d]
                            for i in range(hi - lo):
                                dv[i] += w * sv[i]
            # theta: weighted sum of the ring's slices
            for j in range(kt):
                w = t_weights[j]
                sv = ring[(k - t_base - j) % kt]
                if j == 0:
                    for i in range(n2p):
                        acc[i] = w * sv[i]
                else:
                    for i in range(n2p):
                        acc[i] += w * sv[i]
            # mask, jump, likelihood, on the interior of each row
            dst = out2[k]
            for ix in range(nx):
                row = ix * width + pad
                av = acc[row:row + ny]
                ov = dst[row:row + ny]
                fv = freef[ix]
                qv = words[k, ix]
                if use_factors:
                    for iy in range(ny):
                        fr = fv[iy]
                        t = av[iy] * fr
                        num = keep * t + jump * fr
                        q = qv[iy]
                        p = ((f0[q & 255] * f1[(q >> 8) & 255]) * (f2[(q >> 16) & 255] * f3[(q >> 24) & 255])) * (
                            (f4[(q >> 32) & 255] * f5[(q >> 40) & 255]) * (f6[(q >> 48) & 255] * f7[q >> 56]))
                        v = num * p
                        v = v if v >= 1e-300 else 0.0
                        ov[iy] = v
                        kept += t
                        total += num
                        evidence += v
                else:
                    for iy in range(ny):
                        fr = fv[iy]
                        t = av[iy] * fr
                        num = keep * t + jump * fr
                        num = num if num >= 1e-300 else 0.0
                        ov[iy] = num
                        kept += t
                        total += num
        sums[c, 0] = kept
        sums[c, 1] = total
        sums[c, 2] = evidence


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
def _to_public(buf, pad, scale, out):
    """out[ix, iy, k] = scale * buf[k, ix, pad + iy] (rows of buf read whole, out written in L2)."""
    nt, nx, width = buf.shape
    ny = width - 2 * pad
    for ix in range(nx):
        for k in range(nt):
            row = buf[k, ix, pad:pad + ny]
            for iy in range(ny):
                out[ix, iy, k] = scale * row[iy]


@numba.njit(cache=True)
def _likelihood_public(table_q, factors, freef, out):
    """out[ix, iy, k] = free * prod_i factors[i, table_q[k, ix, iy, i]], table_q (nt, nx, ny, 8)."""
    nt, nx, ny, _ = table_q.shape
    f0, f1, f2, f3 = factors[0], factors[1], factors[2], factors[3]
    f4, f5, f6, f7 = factors[4], factors[5], factors[6], factors[7]
    for ix in range(nx):
        fv = freef[ix]
        for k in range(nt):
            qv = table_q[k, ix]
            for iy in range(ny):
                out[ix, iy, k] = fv[iy] * (f0[qv[iy, 0]] * f1[qv[iy, 1]] * f2[qv[iy, 2]] * f3[qv[iy, 3]]
                                           * f4[qv[iy, 4]] * f5[qv[iy, 5]] * f6[qv[iy, 6]] * f7[qv[iy, 7]])


@numba.njit(cache=True)
def _argmax_public(buf, pad):
    """The first maximum of the interior of buf (nt, nx, ny + 2 pad) in [ix, iy, k] order."""
    m = buf.max()
    nt, nx, width = buf.shape
    for ix in range(nx):
        for iy in range(pad, width - pad):
            for k in range(nt):
                if buf[k, ix, iy] == m:
                    return ix, iy - pad, k
    return 0, 0, 0
