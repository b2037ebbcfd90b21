import math

import numpy as np
import pytest

from beliefbot.localization import LocalizationError, PoseGrid
from beliefbot.maps import Pose, load_map


def test_cell_centres_and_indices_by_hand():
    grid = PoseGrid(load_map("tutorial"), 10, 5, 8)
    assert grid.shape == (10, 5, 8) and grid.dx == 0.5 and grid.dy == 1.0
    np.testing.assert_allclose(grid.xs[:2], [0.25, 0.75])
    np.testing.assert_allclose(grid.thetas, -math.pi + np.arange(8) * math.pi / 4)
    assert grid.pose_to_indices(Pose(0.6, 2.5, 0.0)) == (1, 2, 4)
    assert grid.pose_to_indices(Pose(0.6, 2.5, math.pi / 2 - 0.3)) == (1, 2, 6)
    assert grid.pose_to_indices(Pose(5.0, 5.0, -math.pi)) == (9, 4, 0)
    assert grid.indices_to_pose(1, 2, 6) == Pose(0.75, 2.5, math.pi / 2)


def test_k_shorthand_and_bad_sizes():
    assert PoseGrid(load_map("empty"), 20).shape == (20, 20, 20)
    with pytest.raises(LocalizationError, match="ntheta=0"):
        PoseGrid(load_map("empty"), 20, 20, 0)
    with pytest.raises(LocalizationError, match="outside the map"):
        PoseGrid(load_map("empty"), 20).pose_to_indices(Pose(-1, 0, 0))


def test_free_mask_by_hand():
    # tutorial at 10 x 10: centres 0.25, 0.75, ... The west column (x = 0.25) touches the wall
    # at exactly the robot's radius, so it is blocked; x = 0.75 is free unless near a box.
    grid = PoseGrid(load_map("tutorial"), 10)
    free = grid.free
    assert not free[0, :].any() and not free[-1, :].any()
    assert free[1, 5]                 # (0.75, 2.75): open floor
    assert not free[1, 8]             # (0.75, 4.25): inside the corner box
    assert not free[1, 7]             # (0.75, 3.75): exactly the radius below the box
    assert not free[5, 2]             # (2.75, 1.25): 0.15 m from the thin wall at x = 2.6
    assert free[3, 2]                 # (1.75, 1.25)
