import dataclasses
import math

import numpy as np
import pytest

from beliefbot.localization import LocalizationError, PoseGrid, Quality, quality
from beliefbot.maps import PIONEER_3DX, Map, Pose

POINT_ROBOT = dataclasses.replace(PIONEER_3DX, radius=0.0)
ROOM = Map("room", (0.0, 0.0, 5.0, 5.0), Pose(2.5, 2.5, 0.0))
# mean distance from the centre of a square of side h to its points: h (sqrt 2 + asinh 1) / 6
SQUARE_MEAN = (math.sqrt(2) + math.asinh(1)) / 6


def point_belief(grid, idx):
    b = np.zeros(grid.shape)
    b[idx] = 1.0
    return b


def gaussian_belief(grid, truth, sigma_xy, sigma_th, sub=8):
    """The cell masses of a Gaussian density around truth, integrated over each cell."""
    o = ((np.arange(sub) + 0.5) / sub - 0.5)
    px = np.exp(-((grid.xs[:, None] + o * grid.dx) - truth.x) ** 2 / (2 * sigma_xy ** 2)).mean(axis=1)
    py = np.exp(-((grid.ys[:, None] + o * grid.dy) - truth.y) ** 2 / (2 * sigma_xy ** 2)).mean(axis=1)
    dth = np.angle(np.exp(1j * ((grid.thetas[:, None] + o * grid.dtheta) - truth.theta)))
    pt = np.exp(-dth ** 2 / (2 * sigma_th ** 2)).mean(axis=1)
    b = px[:, None, None] * py[None, :, None] * pt[None, None, :]
    return b / b.sum()


def test_a_point_belief_on_the_truth():
    grid = PoseGrid(ROOM, 100, 100, 72, geometry=POINT_ROBOT)
    idx = (40, 60, 30)
    truth = grid.indices_to_pose(*idx)
    q = quality(grid, point_belief(grid, idx), truth)
    assert q.error_m == 0.0 and q.error_rad == 0.0
    assert q.mass_near_truth == pytest.approx(1.0)
    assert q.normalized_entropy == 0.0
    # the belief is uniform over the 5 cm cell
    assert q.expected_distance_m == pytest.approx(SQUARE_MEAN * 0.05, rel=0.03)


def test_the_uniform_belief():
    grid = PoseGrid(ROOM, 100, 100, 72, geometry=POINT_ROBOT)
    b = np.full(grid.shape, 1.0 / grid.size)
    truth = Pose(2.5, 2.5, 0.123)
    q = quality(grid, b, truth)
    assert q.normalized_entropy == pytest.approx(1.0)
    assert q.mass_near_truth == pytest.approx(math.pi * 0.25 ** 2 / 25.0 * (30 / 360), rel=1e-3)
    assert q.expected_distance_m == pytest.approx(5.0 * SQUARE_MEAN, rel=1e-3)


def test_two_equally_likely_cells():
    grid = PoseGrid(ROOM, 50, 50, 36, geometry=POINT_ROBOT)
    b = np.zeros(grid.shape)
    b[10, 20, 5] = b[30, 20, 5] = 0.5  # 2 m apart along x
    truth = grid.indices_to_pose(30, 20, 5)
    q = quality(grid, b, truth)
    assert q.error_m == pytest.approx(2.0)  # ties: the first cell is the best
    assert q.mass_near_truth == pytest.approx(0.5)
    assert q.normalized_entropy == pytest.approx(math.log(2) / math.log(grid.size))
    assert q.expected_distance_m == pytest.approx(0.5 * 2.0 + 0.5 * SQUARE_MEAN * 0.1, rel=1e-3)


def test_heading_error_wraps_around():
    grid = PoseGrid(ROOM, 10, 10, 36, geometry=POINT_ROBOT)
    b = point_belief(grid, (3, 3, 0))  # heading -pi
    q = quality(grid, b, Pose(grid.xs[3], grid.ys[3], math.pi - 0.01))
    assert q.error_rad == pytest.approx(0.01)


def test_figures_agree_across_grid_resolutions():
    truth = Pose(2.3, 2.6, 0.4)
    sigma_xy, sigma_th = 0.3, 0.3
    # the continuous values for an isotropic Gaussian (the room is far larger than sigma)
    near_xy = 1 - math.exp(-0.25 ** 2 / (2 * sigma_xy ** 2))
    near_th = math.erf(math.radians(15) / (sigma_th * math.sqrt(2)))
    expected_distance = sigma_xy * math.sqrt(math.pi / 2)
    # A histogram cannot say where inside a cell its mass is, so the mass in a region comes
    # out low when cells are as large as the region (25 cm, 18 deg at k = 20); the error
    # shrinks with the cells.
    for shape, mass_tolerance, distance_tolerance in (((20,), 0.2, 0.07), ((50,), 0.04, 0.015),
                                                      ((100, 100, 72), 0.01, 0.005)):
        grid = PoseGrid(ROOM, *shape, geometry=POINT_ROBOT)
        q = quality(grid, gaussian_belief(grid, truth, sigma_xy, sigma_th), truth)
        assert q.mass_near_truth == pytest.approx(near_xy * near_th, rel=mass_tolerance), shape
        assert q.expected_distance_m == pytest.approx(expected_distance, rel=distance_tolerance), shape


def test_quality_is_a_small_frozen_record():
    grid = PoseGrid(ROOM, 10, geometry=POINT_ROBOT)
    q = quality(grid, point_belief(grid, (1, 2, 3)), Pose(1.0, 1.0, 0.0))
    assert list(q.to_dict()) == ["error_m", "error_rad", "expected_distance_m", "mass_near_truth",
                                 "normalized_entropy", "estimate_error_m", "estimate_error_rad"]
    assert all(isinstance(v, float) for v in q.to_dict().values())
    with pytest.raises(dataclasses.FrozenInstanceError):
        q.error_m = 0.0
    assert isinstance(q, Quality)
    with pytest.raises(LocalizationError, match=r"belief of shape \(10, 10\)"):
        quality(grid, np.zeros((10, 10)), Pose(1.0, 1.0, 0.0))


def test_the_estimate_error_is_not_quantised_to_the_cells():
    # half the mass in each of two neighbouring cells, the robot on the line between them: the
    # best cell is half a cell off (0.25 m on a 20-cell 5 m grid), the estimate is on the truth
    grid = PoseGrid(ROOM, 20, 20, 20, geometry=POINT_ROBOT)
    b = np.zeros(grid.shape)
    b[8, 10, 5] = b[9, 10, 5] = 0.5
    truth = Pose((grid.xs[8] + grid.xs[9]) / 2, grid.ys[10], grid.thetas[5])
    q = quality(grid, b, truth)
    assert q.error_m == pytest.approx(grid.dx / 2)
    assert q.estimate_error_m == pytest.approx(0.0, abs=1e-9)
    assert q.estimate_error_rad == pytest.approx(0.0, abs=1e-9)
    # a truth a quarter cell north: the estimate is off by exactly that
    q = quality(grid, b, Pose(truth.x, truth.y + grid.dy / 4, truth.theta))
    assert q.estimate_error_m == pytest.approx(grid.dy / 4)


def test_the_entropy_of_a_belief_larger_than_a_slab_is_summed_whole(rng):
    from beliefbot.localization.metrics import _ENTROPY_SLAB, normalized_entropy
    b = rng.random((70, 64, 72)) ** 8  # several slabs, and zeros in some
    b[3, :, :] = 0.0
    b /= b.sum()
    assert b.size > _ENTROPY_SLAB and 64 * 72 < _ENTROPY_SLAB  # more than one slab of whole rows
    nz = b[b > 0]
    n = 2 * b.size
    assert normalized_entropy(b, n) == pytest.approx(-(nz * np.log(nz)).sum() / math.log(n), rel=1e-12)
