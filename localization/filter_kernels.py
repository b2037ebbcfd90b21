"""The grid filter's compiled kernels (numba), over the fast backend's layout.

The layout (filter_numba.NumbaBelief): a belief buf ndarray (ntheta, nx, ny) float64,
theta-major so that every kernel streams whole rows of y; the range bins stored the same way,
words ndarray (ntheta, nx, ny, n_words) uint64, a cell's sonars eight to a 64-bit word, one
uint8 bin (2 cm, see sensor.quantize_ranges) per byte; a reading's factors ndarray
(8 n_words, 256) float64, sonar i's likelihood relative to its best at each bin (padding
sonars all ones). ``freef`` is the occupiable mask (nx, ny) as float64 0/1.

``fused_update`` is one predict and one correct in a single pass over memory, in chunks of x
rows; ``fused_update_serial`` runs the chunks one after the other, ``fused_update_parallel``
each on its own thread (numba.prange). The arithmetic per cell is the same either way and the
sums are taken afterwards from per-row marginals, so the two give the same bits.
"""

from __future__ import annotations

import types

import numba
import numpy as np


class Scratch:
    """The fused kernel's scratch, per chunk of rows: the xy-moved rows of every heading slice
    for the current x row, an x-moved row (with a row of zeros either side, for the y taps to
    read past its ends), a theta sum row and a likelihood row; allocated once."""

    def __init__(self, chunks: int, ntheta: int, ny: int):
        self.moved = np.zeros((chunks, ntheta, ny))
        self.xrow = np.zeros((chunks, 3 * ny))
        self.acc = np.zeros((chunks, ny))
        self.prow = np.zeros((chunks, ny))

    def arrays(self, chunks: int) -> tuple[np.ndarray, ...]:
        """The scratch of the first ``chunks`` chunks: (moved, xrow, acc, prow)."""
        return self.moved[:chunks], self.xrow[:chunks], self.acc[:chunks], self.prow[:chunks]


def fused_update(buf, x_base, x_weights, y_base, y_weights, t_base, t_weights, keep, jump,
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


fused_update_serial = numba.njit(fastmath={"contract"}, cache=True)(fused_update)
fused_update_parallel = numba.njit(fastmath={"contract"}, cache=True, parallel=True)(
    _renamed(fused_update, "fused_update_parallel"))


@numba.njit(cache=True)
def to_public(buf, scale, out):
    """out[ix, iy, k] = scale * buf[k, ix, iy] (rows of buf read whole, out written in L2)."""
    nt, nx, ny = buf.shape
    for ix in range(nx):
        for k in range(nt):
            row = buf[k, ix]
            for iy in range(ny):
                out[ix, iy, k] = scale * row[iy]


@numba.njit(cache=True)
def likelihood_public(words, factors, freef, out):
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
def argmax_public(buf):
    """The first maximum of buf (nt, nx, ny) in [ix, iy, k] order."""
    m = buf.max()
    nt, nx, ny = buf.shape
    for ix in range(nx):
        for iy in range(ny):
            for k in range(nt):
                if buf[k, ix, iy] == m:
                    return ix, iy, k
    return 0, 0, 0
