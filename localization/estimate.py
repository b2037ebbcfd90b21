"""A continuous pose estimate from a discrete belief: the mean and covariance near its mode.

The mode cell of a grid belief is quantised to the cell size (0.25 m on the lab's 20^3 grid);
the belief's mean over the neighbourhood of the mode is not. Grid and particle filters both
report a ``PoseEstimate``, so runs, metrics and pictures take either.

On a grid the mean is that of a Gaussian fitted to the belief's cells, axis by axis: the
window's marginal along x (y, theta) is read as the cell masses of a normal density, and
its mean and sigma are the maximum-likelihood pair (``binned_gaussian_mean``). Where the
belief spans several cells this is the windowed mean; where it is narrower than a cell (the
lab's 18-degree heading bins hold 99% of the mass in one bin) the windowed mean with mass
spread evenly inside each cell falls back to the cell centre, while the fit reads where the
density sits inside the cell from how much mass leaks into each neighbour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from beliefbot.maps import Pose, wrap_angles

from .grid import PoseGrid

#: default neighbourhood of the mode: half-widths in metres and radians
NEIGHBOURHOOD_M = 0.5
NEIGHBOURHOOD_RAD = math.radians(30.0)


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """pose: the mean (heading: the circular mean). cov: ndarray (3, 3) float64 over
    (x [m], y [m], theta [rad]). mass: the share of the belief the estimate stands for, in [0, 1]."""

    pose: Pose
    cov: np.ndarray
    mass: float

    def sigmas(self) -> tuple[float, float, float]:
        """Standard deviations of x [m], y [m], theta [rad]."""
        return tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(self.cov))

    def to_dict(self) -> dict:
        return {"estimate": [round(v, 6) for v in self.pose.to_list()],
                "covariance": [[round(float(v), 9) for v in row] for row in self.cov],
                "estimate_mass": round(float(self.mass), 6)}


def weighted_pose_stats(x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                        w: np.ndarray) -> tuple[Pose, np.ndarray]:
    """Mean pose and covariance of weighted samples.

    x, y [m], theta [rad], w >= 0: ndarrays of one shape; the weights need not sum to one (all
    zero is an error of the caller's). The heading's mean is circular and its deviations are
    wrapped to [-pi, pi) around it. Returns (mean Pose, cov ndarray (3, 3) float64).
    """
    w = np.asarray(w, dtype=np.float64).ravel()
    total = w.sum()
    p = w / total
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    theta = np.asarray(theta, dtype=np.float64).ravel()
    mx, my = p @ x, p @ y
    mth = math.atan2(p @ np.sin(theta), p @ np.cos(theta))
    d = np.stack([x - mx, y - my, np.mod(theta - mth + math.pi, 2 * math.pi) - math.pi])
    cov = (d * p) @ d.T
    return Pose(mx, my, mth), cov


def window_indices(n: int, centre: int, half: int, *, wrap: bool) -> np.ndarray:
    """Indices centre-half .. centre+half of an axis of n cells, wrapped or clipped to it."""
    idx = np.arange(centre - half, centre + half + 1)
    if wrap:
        return np.unique(idx % n) if 2 * half + 1 >= n else idx % n
    return idx[(idx >= 0) & (idx < n)]


def neighbourhood(grid: PoseGrid, cell: tuple[int, int, int], *, radius_m: float = NEIGHBOURHOOD_M,
                  radius_rad: float = NEIGHBOURHOOD_RAD) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells within radius_m (in x and in y) and radius_rad of ``cell``, at least one cell
    each way: index arrays (ix, iy, itheta) to take an ``np.ix_`` window of a belief."""
    ix, iy, it = cell
    hx = max(1, int(round(radius_m / grid.dx)))
    hy = max(1, int(round(radius_m / grid.dy)))
    ht = max(1, int(round(radius_rad / grid.dtheta)))
    return (window_indices(grid.nx, ix, hx, wrap=False), window_indices(grid.ny, iy, hy, wrap=False),
            window_indices(grid.ntheta, it, ht, wrap=True))


def estimate_in_window(grid: PoseGrid, weights: np.ndarray, ix: np.ndarray, iy: np.ndarray,
                       it: np.ndarray) -> PoseEstimate:
    """The estimate from a window of a normalised belief.

    weights: ndarray (len(ix), len(iy), len(it)), the belief's mass in those cells (a share of
    a belief summing to one). The pose is, on each axis, the mean of the Gaussian fitted to
    the window's marginal (``binned_gaussian_mean``); on a heading window that is the whole
    circle, the circular mean. The covariance is the window's, each cell's mass spread evenly
    over the cell, so it includes the within-cell variance (cell width^2 / 12 on each axis): a
    point mass in one cell is known to its cell, not better.
    """
    weights = np.asarray(weights, dtype=np.float64)
    mass = float(weights.sum())
    if not mass > 0.0:
        centre = grid.indices_to_pose(int(ix[len(ix) // 2]), int(iy[len(iy) // 2]), int(it[len(it) // 2]))
        return PoseEstimate(centre, np.diag([np.inf, np.inf, np.inf]), 0.0)
    X, Y, T = np.meshgrid(grid.xs[ix], grid.ys[iy], grid.thetas[it], indexing="ij")
    mean, cov = weighted_pose_stats(X, Y, T, weights)
    cov = cov + np.diag([grid.dx ** 2, grid.dy ** 2, grid.dtheta ** 2]) / 12.0
    x = grid.xs[ix[0]] + grid.dx * binned_gaussian_mean(weights.sum(axis=(1, 2)))
    y = grid.ys[iy[0]] + grid.dy * binned_gaussian_mean(weights.sum(axis=(0, 2)))
    theta = mean.theta if len(it) == grid.ntheta else float(
        wrap_angles(grid.thetas[it[0]] + grid.dtheta * binned_gaussian_mean(weights.sum(axis=(0, 1)))))
    return PoseEstimate(Pose(x, y, theta), cov, min(1.0, mass))


def estimate(belief: np.ndarray, grid: PoseGrid, cell: tuple[int, int, int] | None = None, *,
             radius_m: float = NEIGHBOURHOOD_M, radius_rad: float = NEIGHBOURHOOD_RAD) -> PoseEstimate:
    """The estimate of a belief (nx, ny, ntheta) summing to one, around ``cell`` (its mode by
    default; pass the filter's own argmax to keep its tie-breaking)."""
    if cell is None:
        cell = tuple(int(i) for i in np.unravel_index(int(np.argmax(belief)), belief.shape))
    ix, iy, it = neighbourhood(grid, cell, radius_m=radius_m, radius_rad=radius_rad)
    return estimate_in_window(grid, belief[np.ix_(ix, iy, it)], ix, iy, it)


def binned_gaussian_mean(masses: np.ndarray) -> float:
    """The mean [cells, from the centre of cell 0] of the normal density whose masses in the
    cells [k - 1/2, k + 1/2], k = 0..n-1, conditioned on the n cells, are most likely to have
    given ``masses`` (ndarray (n,) >= 0, not all zero): the maximum of
    sum_k m_k log(q_k / sum_j q_j) over the mean and sigma (Newton's method from the masses'
    own mean). The estimate of grouped data (Fisher; Dempster, Laird and Rubin 1977, sec. 4.2).

    For a density several cells wide, q_k are its point values and the answer is the masses'
    mean; for one narrower than a cell the neighbours' masses are its tails, and their ratio
    places it inside the middle cell. Where that leaves it undetermined (all the mass in one
    cell, or split evenly between two) the answer stays at the masses' mean."""
    m = np.asarray(masses, dtype=np.float64)
    return float(_fit_binned_gaussian(m / m.sum()))


@numba.njit(cache=True)
def _log_cell_masses(m, mu, log_s):
    """sum_k m_k log(q_k / sum q) for N(mu, exp(log_s)^2) and cells centred on 0..n-1."""
    s = math.exp(log_s)
    n = len(m)
    total = 0.0
    qs = np.empty(n)
    for k in range(n):
        a = (k - 0.5 - mu) / s
        b = (k + 0.5 - mu) / s
        # the difference of two tails where both are small, for precision far from the mean
        if a > 0.0:
            q = 0.5 * (math.erfc(a / math.sqrt(2.0)) - math.erfc(b / math.sqrt(2.0)))
        elif b < 0.0:
            q = 0.5 * (math.erfc(-b / math.sqrt(2.0)) - math.erfc(-a / math.sqrt(2.0)))
        else:
            q = 1.0 - 0.5 * (math.erfc(-a / math.sqrt(2.0)) + math.erfc(b / math.sqrt(2.0)))
        qs[k] = max(q, 1e-300)
        total += qs[k]
    out = 0.0
    for k in range(n):
        if m[k] > 0.0:
            out += m[k] * math.log(qs[k] / total)
    return out


@numba.njit(cache=True)
def _fit_binned_gaussian(m):
    n = len(m)
    mu = 0.0
    for k in range(n):
        mu += m[k] * k
    var = 0.0
    for k in range(n):
        var += m[k] * (k - mu) ** 2
    # start from the masses' mean and spread (at least a tenth of a cell: a narrower start
    # puts every neighbour in a tail too far out to give the step a slope)
    p = np.array([mu, math.log(max(math.sqrt(var), 0.1))])
    lo_log_s = math.log(1e-3)
    h = 1e-4
    f = _log_cell_masses(m, p[0], p[1])
    for _ in range(50):
        g = np.zeros(2)
        H = np.zeros((2, 2))
        for i in range(2):
            e = np.zeros(2)
            e[i] = h
            fp = _log_cell_masses(m, p[0] + e[0], p[1] + e[1])
            fm = _log_cell_masses(m, p[0] - e[0], p[1] - e[1])
            g[i] = (fp - fm) / (2 * h)
            H[i, i] = (fp - 2 * f + fm) / (h * h)
        H[0, 1] = H[1, 0] = (_log_cell_masses(m, p[0] + h, p[1] + h) - _log_cell_masses(m, p[0] + h, p[1] - h)
                             - _log_cell_masses(m, p[0] - h, p[1] + h)
                             + _log_cell_masses(m, p[0] - h, p[1] - h)) / (4 * h * h)
        det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
        if H[0, 0] < 0.0 and det > 0.0:     # concave here: Newton's step
            step = np.array([-(H[1, 1] * g[0] - H[0, 1] * g[1]) / det, -(H[0, 0] * g[1] - H[1, 0] * g[0]) / det])
        else:                               # otherwise up the slope
            step = g * 0.1
        if abs(step[0]) < 1e-9 and abs(step[1]) < 1e-6:
            break
        moved = False
        for _ in range(20):
            q = p + step
            q[0] = min(max(q[0], -0.5), n - 0.5)
            q[1] = max(q[1], lo_log_s)
            fq = _log_cell_masses(m, q[0], q[1])
            if fq > f:
                moved = True
                p, f = q, fq
                break
            step = step * 0.5
        if not moved:
            break
    return p[0]
