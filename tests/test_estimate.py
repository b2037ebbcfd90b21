"""The sub-cell estimate against hand-made beliefs."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import PoseGrid
from beliefbot.localization.estimate import estimate, weighted_pose_stats
from beliefbot.maps import load_map


def _grid(n=20):
    return PoseGrid(load_map("empty"), n)


def _cell_var(g):
    return np.array([g.dx ** 2, g.dy ** 2, g.dtheta ** 2]) / 12.0


def test_point_mass_between_two_cells_lands_between_their_centres():
    g = _grid()
    b = np.zeros(g.shape)
    b[5, 7, 3] = 0.5
    b[6, 7, 3] = 0.5
    e = estimate(b, g)
    # by hand: the mean of two centres dx apart, variance (dx/2)^2 from the split plus dx^2/12
    assert_allclose([e.pose.x, e.pose.y, e.pose.theta],
                    [(g.xs[5] + g.xs[6]) / 2, g.ys[7], g.thetas[3]], atol=1e-12)
    assert_allclose(np.diag(e.cov), [(g.dx / 2) ** 2 + g.dx ** 2 / 12, g.dy ** 2 / 12,
                                     g.dtheta ** 2 / 12], rtol=1e-9)
    assert e.mass == 1.0


def test_a_single_cell_is_known_to_its_cell():
    g = _grid()
    b = np.zeros(g.shape)
    b[3, 4, 5] = 1.0
    e = estimate(b, g)
    assert_allclose(e.pose.to_list(), g.indices_to_pose(3, 4, 5).to_list(), atol=1e-12)
    assert_allclose(e.cov, np.diag(_cell_var(g)), atol=1e-15)


def test_heading_straddling_pi_is_a_circular_mean():
    g = _grid(20)
    b = np.zeros(g.shape)
    # bins 0 (-pi) and 19 (-pi + 19 * 18 deg = 162 deg): mean at 171 deg, not at about 0
    b[10, 10, 0] = 0.5
    b[10, 10, 19] = 0.5
    e = estimate(b, g)
    assert abs(abs(e.pose.theta) - math.radians(171.0)) < 1e-9
    assert_allclose(e.cov[2, 2], math.radians(9.0) ** 2 + g.dtheta ** 2 / 12, rtol=1e-9)


def test_two_modes_use_the_neighbourhood_of_the_larger():
    g = _grid()
    b = np.zeros(g.shape)
    b[2, 2, 2] = 0.35
    b[3, 2, 2] = 0.25
    b[15, 15, 10] = 0.4   # the largest single cell, but the smaller mode
    e = estimate(b, g)
    # the mode is the (15, 15, 10) cell, so its neighbourhood is used: mass 0.4
    assert_allclose(e.pose.to_list(), g.indices_to_pose(15, 15, 10).to_list(), atol=1e-12)
    assert_allclose(e.mass, 0.4)
    # asked around the other mode, the other cells' mean
    e2 = estimate(b, g, (2, 2, 2))
    assert_allclose(e2.pose.x, (0.35 * g.xs[2] + 0.25 * g.xs[3]) / 0.6)
    assert_allclose(e2.mass, 0.6)


def test_weighted_pose_stats_against_numpy_cov():
    rng = np.random.default_rng(3)
    x, y = rng.normal(1, 0.2, 500), rng.normal(2, 0.1, 500)
    th = rng.normal(0.3, 0.05, 500)
    w = rng.uniform(0, 1, 500)
    pose, cov = weighted_pose_stats(x, y, th, w)
    ref = np.cov(np.stack([x, y, th]), aweights=w, bias=True)
    assert_allclose(cov, ref, rtol=1e-6, atol=1e-12)
    assert_allclose([pose.x, pose.y], [np.average(x, weights=w), np.average(y, weights=w)])


def test_filter_estimate_is_within_the_mode_cell_after_set_pose():
    from beliefbot.localization import GridFilter, expected_ranges
    from beliefbot.maps import Pose
    g = _grid(20)
    f = GridFilter(g, expected_ranges(g.map, g))
    true = Pose(g.xs[8] + 0.07, g.ys[9] - 0.05, 0.1)
    f.set_pose(true, (0.05, math.radians(3)))
    e = f.estimate()
    assert math.hypot(e.pose.x - true.x, e.pose.y - true.y) < 0.05
    assert e.mass > 0.99


def test_filter_estimate_reads_the_same_window_in_full_and_selective_updates():
    from beliefbot.localization import GaussianSensor, GridFilter
    from beliefbot.localization.ranges import expected_range_bins
    from beliefbot.maps import Pose
    g = PoseGrid(load_map("tutorial"), 100, 100, 36)
    table = expected_range_bins(g.map, g)
    for selective in (False, True):
        f = GridFilter(g, table, sensor=GaussianSensor(0.05), selective=selective)
        f.set_pose(Pose(1.2, 2.3, 3.1), (0.08, math.radians(8)))  # straddling +-pi
        for _ in range(2):
            f.predict(Pose(0.05, 0.0, 0.05))
            f.correct(table.bins[0, 24, 46] * (5.0 / 255))
        assert f.selective_active is selective
        want = estimate(f.belief, g, f.best_indices())
        got = f.estimate()
        assert_allclose(got.pose.to_list(), want.pose.to_list(), rtol=0, atol=1e-12)
        assert_allclose(got.cov, want.cov, rtol=1e-9, atol=1e-15)
        assert got.mass == pytest.approx(want.mass, rel=1e-12)
