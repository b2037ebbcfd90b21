"""Selective updates of the grid filter (Fox, Burgard and Thrun 1999): once the belief is
concentrated, update only the cells that hold its mass.

Once all but SELECTIVE_ENTER of the mass sits in a box of at most SELECTIVE_MAX_AREA of the
map, the belief is held as a ``Window``: exact values in the box, one floor value in every
occupiable cell elsewhere. An update computes only the box's cover grown by the motion
kernel's reach; the floor is moved by the jump term and scaled by the reading's mean
likelihood over a fixed sample of cells outside the box. When the floor holds more than
SELECTIVE_FLOOR_MAX of the mass after a correct (the reading fits the box badly: a kidnap, an
ambiguous place), or the box outgrows its limit, the update is refused here and the caller
does it in full; the caller also does every SELECTIVE_FULL_EVERY-th update in full, so that
another place that fits the readings better shows up (the floor alone cannot grow a second
mode). In the box, only the heading slices holding mass above the floor, and those the motion
moves it into, are computed; the others are floor too.

This is an approximation of the full update; with nothing left out (SELECTIVE_ENTER and
SELECTIVE_COVER zero, no jumps) it is the full update over the window. Arrays are in the fast
backend's theta-major layout (filter_kernels): values (ntheta, box width, box height) float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .filter_kernels import Scratch, fused_update_serial
from .filter_reference import DEGENERATE_EVIDENCE, Sums
from .grid import PoseGrid
from .motion import MotionKernels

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


@dataclass(frozen=True)
class Box:
    """Cells x0 <= ix < x1, y0 <= iy < y1 (every heading)."""

    x0: int
    x1: int
    y0: int
    y1: int

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def grown(self, rx: int, ry: int, nx: int, ny: int) -> Box:
        return Box(max(0, self.x0 - rx), min(nx, self.x1 + rx), max(0, self.y0 - ry), min(ny, self.y1 + ry))

    def xy(self) -> tuple[slice, slice]:
        return slice(self.x0, self.x1), slice(self.y0, self.y1)


@dataclass
class Window:
    """The selective belief: exact values in ``box`` (every heading), one floor value elsewhere.

    values: ndarray (ntheta, box width, box height) float64, the belief in the box; floor: the
    belief of every occupiable cell outside it; values.sum() + floor * (occupiable cells
    outside) == 1. cover: the part of the box that holds all but SELECTIVE_COVER of the mass.
    """

    box: Box
    values: np.ndarray
    floor: float
    cover: Box


class Selective:
    """What selective updates over one grid need besides the window: the occupiable cells'
    running sums (to count them in a box) and the fixed sample of cells whose likelihood
    stands for the floor's.

    free: (nx, ny) bool occupiable cells; bins: (ntheta, nx, ny, >= n_sonars) uint8 range bins.
    """

    def __init__(self, grid: PoseGrid, free: np.ndarray, bins: np.ndarray, n_sonars: int, n_free: int):
        self._grid = grid
        self._n_free = n_free
        # cells where the floor's mean likelihood is measured: a fixed uniform sample
        rng = np.random.default_rng(0)
        fx, fy = np.nonzero(free)
        pick = rng.integers(0, len(fx), _FLOOR_SAMPLES)
        self._sample_x, self._sample_y = fx[pick], fy[pick]
        self._sample_t = rng.integers(0, grid.ntheta, _FLOOR_SAMPLES)
        self._sample_bins = bins[self._sample_t, self._sample_x, self._sample_y, :n_sonars]
        self._free_cumsum = np.zeros((grid.nx + 1, grid.ny + 1), dtype=np.int64)
        self._free_cumsum[1:, 1:] = free.astype(np.int64).cumsum(0).cumsum(1)

    def free_cells(self, box: Box) -> int:
        """Occupiable (x, y) cells in ``box``."""
        c = self._free_cumsum
        return int(c[box.x1, box.y1] - c[box.x0, box.y1] - c[box.x1, box.y0] + c[box.x0, box.y0])

    def max_area(self) -> int:
        """The largest box, in (x, y) cells, that updates selectively."""
        return int(SELECTIVE_MAX_AREA * self._grid.nx * self._grid.ny)

    def enter(self, buf: np.ndarray, scale: float, marg: np.ndarray) -> Window | None:
        """After a full update: the belief scale * buf (ntheta, nx, ny) as a window if its mass
        is concentrated, else None. marg: the posterior's (x, y) marginal, (nx, ny) float64
        summing to 1; overwritten."""
        g = self._grid
        box = cover_box(marg, SELECTIVE_ENTER, _ENTER_BLOCK)
        if box is None or box.grown(_ENTER_MARGIN, _ENTER_MARGIN, g.nx, g.ny).area > self.max_area():
            return None
        box = box.grown(_ENTER_MARGIN, _ENTER_MARGIN, g.nx, g.ny)
        xs, ys = box.xy()
        values = buf[:, xs, ys] * scale
        # the floor is the mass outside the box, summed there: one minus the mass inside would
        # leave a rounding residue (1e-16) where there is none, which the next readings'
        # likelihood ratios between the window and the floor can grow by orders of magnitude
        marg[xs, ys] = 0.0
        n_out = self._n_free - self.free_cells(box) * g.ntheta
        floor = float(marg.sum()) / n_out if n_out > 0 else 0.0
        return Window(box, values, floor, box)

    def update(self, w: Window, k: MotionKernels, factors: np.ndarray, freef: np.ndarray,
               words: np.ndarray, scratch: Scratch) -> tuple[Window, Sums] | None:
        """One predict + correct of the window ``w``: (the new window, the sums), or None when
        it must be done in full instead. factors (8 n_words, 256), freef (nx, ny) float64 0/1,
        words (ntheta, nx, ny, n_words) uint64: as for filter_kernels.fused_update."""
        g = self._grid
        # the heading slices that hold the window's mass, and how far they move it each way
        # (above the floor: slices the window holds at the floor value are the floor's)
        per_slice = w.values.sum(axis=(1, 2)) - w.floor * self.free_cells(w.box)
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
        box = Box(max(0, c.x0 - xlo), min(g.nx, c.x1 + xhi), max(0, c.y0 - ylo), min(g.ny, c.y1 + yhi))
        src_box = Box(max(0, box.x0 - xhi), min(g.nx, box.x1 + xlo), max(0, box.y0 - yhi), min(g.ny, box.y1 + ylo))
        if src_box.area > self.max_area():
            return None
        xs, ys = src_box.xy()
        free = np.ascontiguousarray(freef[xs, ys])
        src = np.empty((g.ntheta,) + free.shape)
        src[:] = (w.floor * free)[None]
        ox, oy = max(w.box.x0, src_box.x0), max(w.box.y0, src_box.y0)
        ex, ey = min(w.box.x1, src_box.x1), min(w.box.y1, src_box.y1)
        if ox < ex and oy < ey:
            src[:, ox - src_box.x0:ex - src_box.x0, oy - src_box.y0:ey - src_box.y0] = \
                w.values[:, ox - w.box.x0:ex - w.box.x0, oy - w.box.y0:ey - w.box.y0]
        box_words = np.ascontiguousarray(words[:, xs, ys])
        out = np.empty_like(src)
        margs = np.zeros((3,) + free.shape)
        eps = k.jump_probability
        keep, jump = 1.0 - eps, eps / self._n_free
        fused_update_serial(src, k.x_base, k.x_weights, k.y_base, k.y_weights, k.theta_base,
                            k.theta_weights, keep, jump, free, box_words, factors, True, active, w.floor,
                            out_active, out, margs, *scratch.arrays(1))
        cx0, cx1 = box.x0 - src_box.x0, box.x1 - src_box.x0
        cy0, cy1 = box.y0 - src_box.y0, box.y1 - src_box.y0
        kept_in, total_in, evid_in = (float(v) for v in margs[:, cx0:cx1, cy0:cy1].sum(axis=(1, 2)))
        n_out = self._n_free - self.free_cells(box) * int(out_active.sum())
        floor_pred = keep * w.floor + jump
        floor_post = floor_pred * self._mean_likelihood_outside(factors, box, out_active)
        total = total_in + floor_pred * n_out
        evid = evid_in + floor_post * n_out
        evidence = evid / total if total > 0 else 0.0
        if not evidence >= DEGENERATE_EVIDENCE or floor_post * n_out > SELECTIVE_FLOOR_MAX * evid:
            return None
        marg = margs[2, cx0:cx1, cy0:cy1] / evid
        cover = cover_box(marg, SELECTIVE_COVER, 1)
        if cover is None:
            return None
        cover = Box(cover.x0 + box.x0, cover.x1 + box.x0, cover.y0 + box.y0, cover.y1 + box.y0)
        values = out[:, cx0:cx1, cy0:cy1]
        values[~out_active] = floor_post * free[cx0:cx1, cy0:cy1]
        values *= 1.0 / evid
        sums = Sums(False, evidence, 1.0 - (kept_in + w.floor * n_out))
        return Window(box, values, floor_post / evid, cover), sums

    def _mean_likelihood_outside(self, factors: np.ndarray, box: Box, slices: np.ndarray) -> float:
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


def cover_box(marg: np.ndarray, leave_out: float, block: int) -> Box | None:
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
    return Box(x0 * block, min(nx, x1 * block), y0 * block, min(ny, y1 * block))


@numba.njit(cache=True)
def _cover_bounds(mass, bits, leave_out):
    """cover_box's blocks, one pass to sum the mass under each binary exponent (bits: mass's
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

