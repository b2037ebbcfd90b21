"""A continuous pose estimate from a discrete belief: the mean and covariance near its mode.

The mode cell of a grid belief is quantised to the cell size (0.25 m on the lab's 20^3 grid);
the belief's mean over the neighbourhood of the mode is not. Grid and particle filters both
report a ``PoseEstimate``, so runs, metrics and pictures take either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Pose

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
    a belief summing to one). Each cell's mass is spread evenly over the cell, so the
    covariance includes the within-cell variance (cell width^2 / 12 on each axis): a point
    mass in one cell is known to its cell, not better.
    """
    weights = np.asarray(weights, dtype=np.float64)
    mass = float(weights.sum())
    if not mass > 0.0:
        centre = grid.indices_to_pose(int(ix[len(ix) // 2]), int(iy[len(iy) // 2]), int(it[len(it) // 2]))
        return PoseEstimate(centre, np.diag([np.inf, np.inf, np.inf]), 0.0)
    X, Y, T = np.meshgrid(grid.xs[ix], grid.ys[iy], grid.thetas[it], indexing="ij")
    pose, cov = weighted_pose_stats(X, Y, T, weights)
    cov = cov + np.diag([grid.dx ** 2, grid.dy ** 2, grid.dtheta ** 2]) / 12.0
    return PoseEstimate(pose, cov, min(1.0, mass))


def estimate(belief: np.ndarray, grid: PoseGrid, cell: tuple[int, int, int] | None = None, *,
             radius_m: float = NEIGHBOURHOOD_M, radius_rad: float = NEIGHBOURHOOD_RAD) -> PoseEstimate:
    """The estimate of a belief (nx, ny, ntheta) summing to one, around ``cell`` (its mode by
    default; pass the filter's own argmax to keep its tie-breaking)."""
    if cell is None:
        cell = tuple(int(i) for i in np.unravel_index(int(np.argmax(belief)), belief.shape))
    ix, iy, it = neighbourhood(grid, cell, radius_m=radius_m, radius_rad=radius_rad)
    return estimate_in_window(grid, belief[np.ix_(ix, iy, it)], ix, iy, it)
