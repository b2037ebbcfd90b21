"""The sub-cell estimate against hand-made beliefs."""

import math
from statistics import NormalDist

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import PoseGrid
from beliefbot.localization.estimate import binned_gaussian_mean, estimate, weighted_pose_stats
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
    # asked around the other mode: all its mass in two cells side by side, so a density narrower
    # than a cell straddling their shared edge, on the heavier cell's side of it
    e2 = estimate(b, g, (2, 2, 2))
    edge = g.xs[2] + g.dx / 2
    assert edge - 0.25 * g.dx < e2.pose.x < edge
    assert_allclose(e2.mass, 0.6)


def test_a_heading_narrower_than_its_bin_is_placed_by_the_mass_its_neighbours_hold():
    # 11% of the mass one bin down, 0.1% one bin up: by hand, the normal density with exactly
    # these masses in the three bins (its tails beyond them are below 1e-8) has its edges at
    # the quantiles, (-1/2 - mu) / s = Phi^-1(0.11) and (1/2 - mu) / s = Phi^-1(0.999), in bins
    g = _grid(20)
    b = np.zeros(g.shape)
    b[10, 10, 4:7] = [0.11, 0.889, 0.001]
    lo, hi = NormalDist().inv_cdf(0.11), NormalDist().inv_cdf(0.999)
    s = 1.0 / (hi - lo)
    mu = -0.5 - s * lo
    e = estimate(b, g)
    assert mu == pytest.approx(-0.216, abs=0.001)    # a fifth of a bin (3.9 deg) from its centre
    assert e.pose.theta == pytest.approx(g.thetas[5] + mu * g.dtheta, abs=1e-6)
    # nearly twice as far as the windowed mean with each bin's mass spread evenly over it
    # (0.889 * 0 - 0.11 + 0.001 = -0.109 of a bin, 2.0 deg)
    assert abs(e.pose.theta - g.thetas[5]) > 1.9 * 0.109 * g.dtheta
    # the same along x
    bx = np.zeros(g.shape)
    bx[6:9, 10, 3] = [0.11, 0.889, 0.001]
    assert estimate(bx, g).pose.x == pytest.approx(g.xs[7] + mu * g.dx, abs=1e-6)


def test_binned_gaussian_mean_of_a_density_wider_than_the_cells_is_its_mean():
    # the masses a normal density N(3.3, 1.5^2) puts in 11 cells centred on 0..10: its mean back
    cdf = NormalDist(3.3, 1.5).cdf
    masses = np.array([cdf(k + 0.5) - cdf(k - 0.5) for k in range(11)])
    assert binned_gaussian_mean(masses) == pytest.approx(3.3, abs=1e-6)
    # and for one narrower than a cell, inside the middle one
    cdf = NormalDist(5.2, 0.3).cdf
    masses = np.array([cdf(k + 0.5) - cdf(k - 0.5) for k in range(11)])
    assert binned_gaussian_mean(masses) == pytest.approx(5.2, abs=1e-6)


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
