"""The grid filter's arithmetic written plainly in numpy, in the public layout: the reference
that the compiled backend (filter_numba) is held to, and the filter's ``backend="numpy"``.

Beliefs here are ndarray (nx, ny, ntheta) float64, indexed [ix, iy, itheta], summing to 1 and
zero on cells the robot cannot occupy; ``free`` is the (nx, ny) bool mask of occupiable (x, y)
cells and ``n_free`` the number of occupiable cells, free.sum() * ntheta. A predict moves the
belief by the motion kernels, masks it, mixes in the jump term and renormalises; a correct
multiplies by Pr(o | s), the product over sonars of the reading's factors at each cell's range
bins, and renormalises (filter.py's docstring has the formulas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .grid import PoseGrid
from .motion import MotionKernels

#: a correct whose evidence (relative to a perfect match everywhere) is below this is refused
DEGENERATE_EVIDENCE = 1e-150
#: posterior values below this (before normalising) are flushed to zero
FLUSH = 1e-300


@dataclass(frozen=True)
class Sums:
    """What a correct pass measured: all figures relative to a normalised prior."""

    degenerate: bool
    evidence: float      # sum_s b(s) prod_i factors  (== Pr(o|b) / exp(log_peak))
    lost_mass: float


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
    if not total > FLUSH:  # everything moved into walls and nothing may jump: start over
        return mask / float(n_free), lost
    return num / total, lost


def correct_reference(belief: np.ndarray, table_q: np.ndarray,
                      factors: np.ndarray) -> tuple[np.ndarray, Sums]:
    """The sensor update, written plainly: belief (nx, ny, ntheta) sums to 1, table_q
    (nx, ny, ntheta, n_sonars) uint8 bins, factors (n_sonars, 256) -> (posterior, sums)."""
    p = np.prod(factors[np.arange(factors.shape[0]), table_q], axis=-1)
    v = belief * p
    v[v < FLUSH] = 0.0
    z = float(v.sum())
    if z < DEGENERATE_EVIDENCE:
        return belief, Sums(True, z, 0.0)
    return v / z, Sums(False, z, 0.0)


def log_evidence_reference(table_q: np.ndarray, belief: np.ndarray, log_lut: np.ndarray,
                  observed: np.ndarray) -> float:
    """log sum_s b(s) Pr(o | s) computed in log space, for readings too unlikely for the linear
    product; table_q (..., n_sonars) and belief (...) in the same layout."""
    columns = log_lut[np.arange(len(observed)), :, observed]  # (n_sonars, 256)
    ll = columns[np.arange(len(observed)), table_q].sum(axis=-1)
    with np.errstate(divide="ignore"):
        lb = np.log(belief) + ll
    m = float(lb.max())
    return m + math.log(float(np.exp(lb - m).sum())) if math.isfinite(m) else -math.inf


class NumpyBelief:
    """The reference backend: a normalised float64 belief in the public layout, eager updates."""

    #: the reference never updates selectively
    selective_updates = 0
    selective_active = False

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

    def correct(self, factors: np.ndarray) -> Sums:
        self._b, sums = correct_reference(self._b, self._table_q, factors)
        sums = Sums(sums.degenerate, sums.evidence, self._lost)
        self._lost = 0.0
        return sums

    def log_evidence(self, log_lut: np.ndarray, observed: np.ndarray) -> float:
        return log_evidence_reference(self._table_q, self._b, log_lut, observed)

    def likelihood(self, factors: np.ndarray) -> np.ndarray:
        p = np.prod(factors[np.arange(factors.shape[0]), self._table_q], axis=-1)
        return p * self._free[:, :, None]

    def argmax(self) -> tuple[int, int, int]:
        return tuple(int(i) for i in np.unravel_index(int(np.argmax(self._b)), self._b.shape))

    def values(self, ix: np.ndarray, iy: np.ndarray, it: np.ndarray) -> np.ndarray:
        return self._b[np.ix_(ix, iy, it)]

    def bins_at(self, ix: np.ndarray, iy: np.ndarray, it: np.ndarray) -> np.ndarray:
        return self._table_q[np.ix_(ix, iy, it)]


