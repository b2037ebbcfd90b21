"""The grid filter's fast backend: the belief in the compiled kernels' layout, the predict
held until the next correct and run fused with it, selective updates once the belief is
concentrated.

The belief is scale * buf, buf ndarray (ntheta, nx, ny) float64 (filter_kernels describes the
layout), or, while selective, a selective.Window. The result does not depend on the number of
threads: each runs the same arithmetic on its own chunk of x rows.
"""

from __future__ import annotations

import numpy as np

from . import selective as sel
from .filter_kernels import (Scratch, argmax_public, fused_update_parallel, fused_update_serial,
                             likelihood_public, to_public)
from .filter_reference import DEGENERATE_EVIDENCE, FLUSH, Sums, log_evidence_reference
from .grid import PoseGrid
from .motion import MotionKernels


class NumbaBelief:
    """The belief as scale * buf, buf ndarray (ntheta, nx, ny) float64, zero where blocked.

    Theta-major so that every kernel streams whole rows; the table is stored the same way,
    (ntheta, nx, ny, 8 * n_words) uint8 bins, a cell's sonars read as n_words 64-bit words
    (a ring that is not a multiple of eight is padded with factor-1 columns). A predict is only
    recorded; the next correct (or anything that needs the belief) runs it, fused with the
    correct in one pass.

    threads: the chunks of x rows an update is split into, each on its own thread when more
    than one (at most nx). selective: hold the belief as a window once it is concentrated and
    update only that (selective.py); every SELECTIVE_FULL_EVERY-th update, and any the window
    cannot do, is full.
    """

    def __init__(self, grid: PoseGrid, bins: np.ndarray, free: np.ndarray, n_free: int,
                 threads: int, selective: bool):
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
        #: chunks of x rows an update is split into, each on its own thread when more than one
        self.chunks = max(1, min(int(threads), grid.nx))
        self._scratch = Scratch(self.chunks, grid.ntheta, grid.ny)
        self._identity = MotionKernels.identity(grid)
        self._ones = np.ones((width, 256))
        self._all_slices = np.ones(grid.ntheta, dtype=np.bool_)
        self.selective = selective
        self._selective = sel.Selective(grid, free, self._bins, self._n_sonars, n_free) if selective else None
        self._win: sel.Window | None = None
        self._since_full = 0
        #: updates done selectively and in full since construction
        self.selective_updates = 0
        self.full_updates = 0

    @property
    def selective_active(self) -> bool:
        """True while the belief is held as a window."""
        return self._win is not None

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
            to_public(self._buf, self._scale, out)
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

    def correct(self, factors: np.ndarray) -> Sums:
        factors = self._padded(factors)
        kernels, self._pending = self._pending, None
        if self._win is not None and self._since_full < sel.SELECTIVE_FULL_EVERY - 1:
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
            if not total > FLUSH:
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
            return Sums(True, evidence, lost)
        self._swap(evid)
        if self.selective:
            self._maybe_enter()
        return Sums(False, evidence, lost)

    def log_evidence(self, log_lut: np.ndarray, observed: np.ndarray) -> float:
        self._materialise()
        tq = self._bins[..., :self._n_sonars]
        return log_evidence_reference(tq, self._buf * self._scale, log_lut, observed)

    def bins_at(self, ix: np.ndarray, iy: np.ndarray, it: np.ndarray) -> np.ndarray:
        """The cells' nominal range bins on np.ix_(ix, iy, it): ndarray (len(ix), len(iy),
        len(it), n_sonars) uint8."""
        return self._bins[np.ix_(it, ix, iy)][..., :self._n_sonars].transpose(1, 2, 0, 3)

    def likelihood(self, factors: np.ndarray) -> np.ndarray:
        out = np.empty(self._grid.shape)
        likelihood_public(self._words, self._padded(factors), self._freef, out)
        return out

    def argmax(self) -> tuple[int, int, int]:
        self._flush_pending()
        w = self._win
        if w is not None and w.values.max() > w.floor:
            ix, iy, ith = argmax_public(w.values)
            return int(ix) + w.box.x0, int(iy) + w.box.y0, int(ith)
        self._materialise()
        ix, iy, ith = argmax_public(self._buf)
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
        if total > FLUSH:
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
        kernel = fused_update_parallel if self.chunks > 1 else fused_update_serial
        kernel(self._buf, k.x_base, k.x_weights * self._scale, k.y_base, k.y_weights,
               k.theta_base, k.theta_weights, 1.0 - eps, eps / self._n_free, self._freef,
               self._words, factors, use_factors, self._all_slices, 0.0, self._all_slices, self._out,
               self._margs, *self._scratch.arrays(self.chunks))
        kept, total, evid = (float(v) for v in self._margs.sum(axis=(1, 2)))
        return kept, total, evid

    def _swap(self, total: float) -> None:
        self._buf, self._out = self._out, self._buf
        self._scale = 1.0 / total

    # -- the selective update ------------------------------------------------------------------

    def _maybe_enter(self) -> None:
        """After a full update: hold the belief as a window if its mass is concentrated."""
        marg = self._margs[2] * self._scale  # the posterior's (x, y) marginal
        self._win = self._selective.enter(self._buf, self._scale, marg)

    def _materialise(self) -> None:
        """Leave the selective belief: write the window and the floor into the full buffer."""
        w, self._win = self._win, None
        if w is None:
            return
        self._buf[:] = w.floor * self._freef[None, :, :]
        xs, ys = w.box.xy()
        self._buf[:, xs, ys] = w.values
        self._scale = 1.0

    def _selective_update(self, k: MotionKernels, factors: np.ndarray) -> Sums | None:
        """One predict + correct on the window; None when it must be done in full instead."""
        done = self._selective.update(self._win, k, factors, self._freef, self._words, self._scratch)
        if done is None:
            return None
        self._win, sums = done
        return sums
