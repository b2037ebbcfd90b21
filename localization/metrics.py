"""How well a belief over the pose grid localizes, against the true pose.

The figures are meant to compare across grid resolutions, so the belief is read as what a
histogram filter's belief is, a density that is uniform inside each cell: the expected
distance and the mass near the truth integrate over the cells' areas (and heading bins)
instead of treating each cell as its centre point. The best pose is the centre of the most
likely cell, as the filter reports it; the estimate is the sub-cell pose fitted to the belief
near that cell (localization.estimate), which is not quantised to the cells, and the figures that say how well
a run localized (convergence, tracking error, recovery) score the estimate.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from beliefbot.maps import Pose, wrap_angles

from .errors import LocalizationError
from .estimate import PoseEstimate, estimate as belief_estimate
from .grid import PoseGrid

NEAR_M = 0.25
NEAR_RAD = math.radians(15.0)
# sub-samples per cell side for the in-cell averages (expected distance, mass in the disc)
_SUB = 4
_SUB_NEAR = 16


@dataclass(frozen=True)
class Quality:
    """Localization quality of one belief against the truth.

    error_m: distance from the best pose (the most likely cell's centre) to the truth.
    error_rad: |best heading - true heading|, in [0, pi].
    expected_distance_m: E[distance to the true position] under the belief.
    mass_near_truth: probability within NEAR_M (0.25 m) and NEAR_RAD (15 deg) of the truth.
    normalized_entropy: entropy / log(number of occupiable cells): 1 uniform, 0 one cell.
    estimate_error_m, estimate_error_rad: the same as error_m and error_rad for the sub-cell
        estimate (fitted to the belief near its best cell).
    """

    error_m: float
    error_rad: float
    expected_distance_m: float
    mass_near_truth: float
    normalized_entropy: float
    estimate_error_m: float
    estimate_error_rad: float

    def to_dict(self) -> dict:
        return asdict(self)


def quality(grid: PoseGrid, belief: np.ndarray, true_pose: Pose, *, near_m: float = NEAR_M,
            near_rad: float = NEAR_RAD, estimate: PoseEstimate | None = None) -> Quality:
    """The quality figures of ``belief``, ndarray (nx, ny, ntheta) summing to 1, on ``grid``.

    ``estimate``: the filter's own (GridFilter.estimate()); by default the belief's, around
    its most likely cell."""
    b = np.asarray(belief, dtype=np.float64)
    if b.shape != grid.shape:
        raise LocalizationError(f"belief of shape {b.shape}; the grid {grid!r} needs {grid.shape}")
    cell = np.unravel_index(int(np.argmax(b)), b.shape)
    best = grid.indices_to_pose(*cell)
    est = estimate if estimate is not None else belief_estimate(b, grid, tuple(int(i) for i in cell))
    xy = b.sum(axis=2)
    dist = _mean_cell_distance(grid, true_pose.x, true_pose.y)
    (i0, i1, j0, j1), near_xy = _disc_fraction(grid, true_pose.x, true_pose.y, near_m)
    near_th = _arc_fraction(grid, true_pose.theta, near_rad)
    return Quality(
        error_m=best.distance_to(true_pose),
        error_rad=best.angle_to(true_pose),
        expected_distance_m=float((xy * dist).sum()),
        mass_near_truth=float(np.einsum("ij,ijk,k->", near_xy, b[i0:i1, j0:j1], near_th)),
        normalized_entropy=normalized_entropy(b, int(grid.free.sum()) * grid.ntheta),
        estimate_error_m=est.pose.distance_to(true_pose),
        estimate_error_rad=est.pose.angle_to(true_pose),
    )


def normalized_entropy(belief: np.ndarray, n_cells: int) -> float:
    """-sum b log b / log(n_cells), for a belief over n_cells occupiable cells.

    Summed a slab of x rows at a time, so that a building-sized belief needs no belief-sized
    temporaries."""
    if n_cells <= 1:
        return 0.0
    p = np.asarray(belief, dtype=np.float64)
    rows = max(1, _ENTROPY_SLAB // max(1, p[0].size))
    total = 0.0
    for i in range(0, len(p), rows):
        slab = p[i:i + rows]
        # 0 log 0 = 0; taking log(1) there also keeps numpy's log off its slow path for zeros
        total += float((slab * np.log(np.where(slab > 0, slab, 1.0))).sum())
    return -total / math.log(n_cells)


#: normalized_entropy's slabs hold about this many cells
_ENTROPY_SLAB = 1 << 18


def _sub_offsets(n: int) -> np.ndarray:
    """Midpoints of n equal parts of a unit cell, centred on 0."""
    return (np.arange(n) + 0.5) / n - 0.5


def _mean_cell_distance(grid: PoseGrid, x: float, y: float) -> np.ndarray:
    """Mean distance from (x, y) to the points of each cell: ndarray (nx, ny), metres."""
    ox = _sub_offsets(_SUB) * grid.dx
    oy = _sub_offsets(_SUB) * grid.dy
    px = (grid.xs[:, None] + ox[None, :] - x) ** 2  # (nx, S)
    py = (grid.ys[:, None] + oy[None, :] - y) ** 2  # (ny, S)
    d = np.sqrt(px[:, None, :, None] + py[None, :, None, :])  # (nx, ny, S, S)
    return d.mean(axis=(2, 3))


def _disc_fraction(grid: PoseGrid, x: float, y: float, r: float):
    """Share of each cell's area within r of (x, y), over the cells the disc can touch:
    ((i0, i1, j0, j1), ndarray (i1 - i0, j1 - j0) in [0, 1]); every other cell has none."""
    xmin, ymin = grid.map.bounds[0], grid.map.bounds[1]
    i0 = min(max(0, math.floor((x - r - xmin) / grid.dx)), grid.nx)
    i1 = max(min(grid.nx, math.floor((x + r - xmin) / grid.dx) + 1), i0)
    j0 = min(max(0, math.floor((y - r - ymin) / grid.dy)), grid.ny)
    j1 = max(min(grid.ny, math.floor((y + r - ymin) / grid.dy) + 1), j0)
    ox = _sub_offsets(_SUB_NEAR) * grid.dx
    oy = _sub_offsets(_SUB_NEAR) * grid.dy
    px = (grid.xs[i0:i1, None] + ox[None, :] - x) ** 2
    py = (grid.ys[j0:j1, None] + oy[None, :] - y) ** 2
    inside = (px[:, None, :, None] + py[None, :, None, :]) <= r * r
    return (i0, i1, j0, j1), inside.mean(axis=(2, 3)) if inside.size else np.zeros((i1 - i0, j1 - j0))


def _arc_fraction(grid: PoseGrid, theta: float, half_width: float) -> np.ndarray:
    """Share of each heading bin within half_width of theta: ndarray (ntheta,) in [0, 1]."""
    h = grid.dtheta / 2.0
    delta = np.abs(wrap_angles(grid.thetas - theta))
    overlap = np.minimum(delta + h, half_width) - np.maximum(delta - h, -half_width)
    return np.clip(overlap / grid.dtheta, 0.0, 1.0)
