import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import GridFilter, LocalizationError, MotionModel, PoseGrid, PoseSpread
from beliefbot.localization.filter_reference import predict_reference
from beliefbot.localization.motion import MotionKernels, shift_kernels
from beliefbot.maps import PIONEER_3DX, Map, Pose

# a robot of radius 0 in an empty room: every cell is occupiable, nothing is lost but at the edges
POINT_ROBOT = dataclasses.replace(PIONEER_3DX, radius=0.0)
EMPTY = Map("empty", (0.0, 0.0, 5.0, 5.0), Pose(2.5, 2.5, 0.0))
NO_TURN_NOISE = MotionModel(rot_per_rad=0.0, rot_per_m=0.0, sigma_theta_floor_rad=0.0, jump_probability=0.0)


def kernel_moments(base, weights):
    offsets = base[:, None] + np.arange(weights.shape[1])[None, :]
    mean = (weights * offsets).sum(axis=1)
    var = (weights * (offsets - mean[:, None]) ** 2).sum(axis=1)
    return mean, var


def neutral_filter(grid, motion, backend):
    """A filter whose readings carry no information: every cell expects the same ranges."""
    table = np.full(grid.shape + (8,), 3.0, dtype=np.float32)
    return GridFilter(grid, table, motion=motion, backend=backend)


def test_shift_of_a_third_of_a_cell_without_noise_is_linear_interpolation():
    base, w = shift_kernels(np.array([1 / 3, -1 / 3]), 0.0)
    # offsets base + j; a third of a cell forward: 2/3 stays, 1/3 moves one cell on
    assert base.tolist() == [-1, -2]
    assert_allclose(w[0], [0, 2 / 3, 1 / 3, 0])
    assert_allclose(w[1], [0, 1 / 3, 2 / 3, 0])


def test_kernels_have_the_shift_as_mean_and_the_matched_variance(rng):
    shifts = rng.uniform(-7, 7, 50)
    for variance in (0.0, 0.1, 0.3):
        base, w = shift_kernels(shifts, variance)
        assert_allclose(w.sum(axis=1), 1.0)
        assert (w >= 0).all()
        mean, var = kernel_moments(base, w)
        frac = shifts - np.floor(shifts)
        assert_allclose(mean, shifts, atol=1e-12)
        # exact in the 3-tap regime: interpolation's own f(1-f) topped up to the model's
        assert_allclose(var, np.maximum(variance, frac * (1 - frac)), atol=1e-12)
    base, w = shift_kernels(shifts, 4.0)  # a wide, sampled Gaussian
    mean, var = kernel_moments(base, w)
    assert_allclose(mean, shifts, atol=1e-12)
    assert_allclose(var, 4.0, rtol=0.05)


def test_noise_grows_with_the_motion():
    m = MotionModel(trans_per_m=0.1, trans_per_rad=0.02, rot_per_rad=0.1, rot_per_m=0.05,
                    sigma_xy_floor_m=0.02, sigma_theta_floor_rad=0.03)
    assert m.sigmas(Pose(0, 0, 0)) == (0.02, 0.03)
    sxy, sth = m.sigmas(Pose(3.0, 4.0, 0.5))
    assert sxy == pytest.approx(math.sqrt(0.02 ** 2 + 0.5 ** 2 + 0.01 ** 2))
    assert sth == pytest.approx(math.sqrt(0.03 ** 2 + 0.05 ** 2 + 0.25 ** 2))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_motion_preserves_mass_away_from_the_edges(backend):
    grid = PoseGrid(EMPTY, 20, geometry=POINT_ROBOT)
    filt = neutral_filter(grid, MotionModel(jump_probability=0.0), backend)
    filt.set_pose(Pose(2.5, 2.5, 0.3), PoseSpread(0.2, 0.3))
    filt.predict(Pose(0.3, -0.1, 0.4))
    c = filt.correct(np.full(8, 3.0))
    assert c.lost_mass == pytest.approx(0.0, abs=1e-9)
    assert filt.belief.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_mass_moved_off_the_map_is_lost(backend):
    grid = PoseGrid(EMPTY, 20, geometry=POINT_ROBOT)
    exact = MotionModel(trans_per_m=0, trans_per_rad=0, rot_per_rad=0, rot_per_m=0,
                        sigma_xy_floor_m=0, sigma_theta_floor_rad=0, jump_probability=0)
    filt = neutral_filter(grid, exact, backend)
    east = grid.ntheta // 2  # heading 0
    filt.set_pose(grid.indices_to_pose(grid.nx - 1, 5, east), PoseSpread(0, 0))
    filt.predict(Pose(grid.dx / 3, 0, 0))  # a third of the last column's mass leaves the room
    assert filt.correct(np.full(8, 3.0)).lost_mass == pytest.approx(1 / 3)
    b = filt.belief
    assert b.sum() == pytest.approx(1.0)
    assert b[grid.nx - 1, 5, east] == pytest.approx(1.0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_point_belief_moves_by_the_delta_rotated_into_each_heading(backend):
    grid = PoseGrid(EMPTY, 25, 25, 16, geometry=POINT_ROBOT)
    filt = neutral_filter(grid, NO_TURN_NOISE, backend)
    start = grid.indices_to_pose(12, 12, 0)
    filt.set_pose(start, PoseSpread(0.0, 1e9))  # one square, every heading equally
    delta = Pose(0.37, -0.11, 0.0)
    filt.predict(delta)
    b = filt.belief
    per_slice = b.sum(axis=(0, 1))
    assert_allclose(per_slice, 1 / grid.ntheta)
    mean_x = np.einsum("ijk,i->k", b, grid.xs) / per_slice
    mean_y = np.einsum("ijk,j->k", b, grid.ys) / per_slice
    c, s = np.cos(grid.thetas), np.sin(grid.thetas)
    assert_allclose(mean_x, start.x + c * delta.x - s * delta.y, atol=1e-9)
    assert_allclose(mean_y, start.y + s * delta.x + c * delta.y, atol=1e-9)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_turn_moves_the_heading_by_a_fraction_of_a_bin(backend):
    grid = PoseGrid(EMPTY, 10, 10, 36, geometry=POINT_ROBOT)
    filt = neutral_filter(grid, MotionModel(jump_probability=0.0), backend)
    filt.set_pose(grid.indices_to_pose(5, 5, 10), PoseSpread(0, 0))
    turn = 1.3 * grid.dtheta
    filt.predict(Pose(0, 0, turn))
    heading = filt.belief.sum(axis=(0, 1))
    assert (np.arange(36) * heading).sum() == pytest.approx(10 + 1.3, abs=1e-9)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_sub_cell_motions_add_up_on_a_coarse_grid(backend):
    grid = PoseGrid(EMPTY, 20, geometry=POINT_ROBOT)  # 25 cm cells
    filt = neutral_filter(grid, NO_TURN_NOISE, backend)
    east = grid.ntheta // 2
    filt.set_pose(grid.indices_to_pose(4, 10, east), PoseSpread(0, 0))
    for _ in range(12):
        filt.predict(Pose(grid.dx / 3, 0, 0))  # rounding would never move at all
        filt.correct(np.full(8, 3.0))
    mean_ix = (np.arange(grid.nx) * filt.belief.sum(axis=(1, 2))).sum()
    assert mean_ix == pytest.approx(4 + 4, abs=1e-9)


def test_jumps_put_mass_on_every_occupiable_cell(tutorial_grid):
    eps = 0.01
    grid = tutorial_grid
    free = grid.free
    assert free[2, 2]
    b = np.zeros(grid.shape)
    b[2, 2, 3] = 1.0
    n_free = int(free.sum()) * grid.ntheta
    after, lost = predict_reference(b, MotionKernels.identity(grid), free, n_free)
    assert lost == 0.0
    assert_allclose(after, b)
    jumped = dataclasses.replace(MotionKernels.identity(grid), jump_probability=eps)
    after, _ = predict_reference(b, jumped, free, n_free)
    assert_allclose(after[free].min(), eps / n_free)
    assert after[2, 2, 3] == pytest.approx(1 - eps + eps / n_free)
    assert (after[~free] == 0).all()


@pytest.mark.parametrize("field, value, message", [
    ("trans_per_m", -0.1, "trans_per_m=-0.1; expected a value >= 0"),
    ("jump_probability", 1.0, "jump_probability=1.0; expected a probability below 1"),
    ("rot_per_m", float("nan"), "rot_per_m=nan; expected a finite number"),
    ("sigma_xy_floor_m", "0.1", "expected a finite number"),
])
def test_bad_parameters_are_refused(field, value, message):
    with pytest.raises(LocalizationError, match=message):
        MotionModel(**{field: value})


def test_dict_round_trip_and_unknown_fields():
    m = MotionModel(trans_per_m=0.2, jump_probability=0.01)
    assert MotionModel.from_dict(m.to_dict()) == m
    with pytest.raises(LocalizationError, match="unknown field 'alpha1'"):
        MotionModel.from_dict({"alpha1": 0.1})


def test_a_non_finite_delta_is_refused(tutorial_grid):
    with pytest.raises(LocalizationError, match="not finite"):
        MotionModel().kernels(Pose(float("inf"), 0, 0), tutorial_grid)


@pytest.fixture
def tutorial_grid():
    from beliefbot.maps import load_map
    return PoseGrid(load_map("tutorial"), 12, 12, 8)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("delta", [Pose(1.0, 0.0, 0.5), Pose(0.3, 0.2, -1.2), Pose(0.0, 0.0, 0.0)])
def test_the_predicted_spread_is_the_models_stated_noise(backend, delta):
    # a point belief on a fine grid (5 cm, 5 deg) in an empty room, moved once by a noisy
    # model without jumps: its spread in metres and radians is what MotionModel.sigmas says
    # (each axis' discrete Gaussian is truncated at 3 sigma, which keeps 97.3% of the variance)
    grid = PoseGrid(Map("room", (0.0, 0.0, 6.0, 6.0), Pose(3.0, 3.0, 0.0)), 120, 120, 72, geometry=POINT_ROBOT)
    motion = MotionModel(trans_per_m=0.15, trans_per_rad=0.05, rot_per_rad=0.15, rot_per_m=0.1,
                         sigma_xy_floor_m=0.08, sigma_theta_floor_rad=0.1, jump_probability=0.0)
    f = neutral_filter(grid, motion, backend)
    start = grid.indices_to_pose(50, 60, 20)
    f.set_pose(start, (0.0, 0.0))
    f.predict(delta)
    b = f.belief
    assert b.sum() == pytest.approx(1.0)
    px, py, pt = b.sum(axis=(1, 2)), b.sum(axis=(0, 2)), b.sum(axis=(0, 1))
    var_x = px @ grid.xs ** 2 - (px @ grid.xs) ** 2
    var_y = py @ grid.ys ** 2 - (py @ grid.ys) ** 2
    mean_t = math.atan2(pt @ np.sin(grid.thetas), pt @ np.cos(grid.thetas))
    var_t = pt @ (np.angle(np.exp(1j * (grid.thetas - mean_t))) ** 2)
    sigma_xy, sigma_theta = motion.sigmas(delta)
    assert sigma_xy / grid.dx > 1.5 and sigma_theta / grid.dtheta > 1.1  # wider than the interpolation
    kept = 0.973
    assert math.sqrt(var_x) == pytest.approx(sigma_xy * math.sqrt(kept), rel=0.05)
    assert math.sqrt(var_y) == pytest.approx(sigma_xy * math.sqrt(kept), rel=0.05)
    assert math.sqrt(var_t) == pytest.approx(sigma_theta * math.sqrt(kept), rel=0.05)
    # and the mean moved by the delta from the start
    end = start @ delta
    assert px @ grid.xs == pytest.approx(end.x, abs=0.01) and py @ grid.ys == pytest.approx(end.y, abs=0.01)


def test_a_gap_is_half_its_most_motion_with_a_uniforms_variance_added():
    model = MotionModel()
    mean, sigma_xy, sigma_theta = model.gap_motion((0.6, -0.4))
    assert mean == Pose(0.3, 0.0, -0.2)
    # by hand: the model's noise for (0.3 m, 0.2 rad), then (most)^2 / 12 on each axis
    assert sigma_xy == pytest.approx(math.sqrt(0.02 ** 2 + (0.10 * 0.3) ** 2 + (0.02 * 0.2) ** 2 + 0.6 ** 2 / 12))
    assert sigma_theta == pytest.approx(math.sqrt(math.radians(2) ** 2 + (0.10 * 0.2) ** 2 + (0.05 * 0.3) ** 2
                                                  + 0.4 ** 2 / 12))
    standing = model.gap_motion((0.0, 0.0))
    assert standing == (Pose(0, 0, 0), *model.sigmas(Pose(0, 0, 0)))   # nothing commanded: a standing robot
    with pytest.raises(LocalizationError, match="not finite"):
        model.gap_motion((math.inf, 0.0))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_grid_filters_gap_moves_the_mean_by_half_and_spreads_by_the_model(backend):
    grid = PoseGrid(EMPTY, 100, 100, 8, geometry=POINT_ROBOT)  # 5 cm cells
    filt = neutral_filter(grid, NO_TURN_NOISE, backend)
    east = grid.ntheta // 2
    assert grid.thetas[east] == pytest.approx(0.0)
    start = grid.indices_to_pose(30, 50, east)
    filt.set_pose(start, PoseSpread(0, 0))
    filt.predict_gap((0.6, 0.0))
    b = filt.belief
    xs = grid.xs
    px = b.sum(axis=(1, 2))
    mean = (px * xs).sum()
    sd = math.sqrt((px * (xs - mean) ** 2).sum())
    _, sigma_xy, _ = NO_TURN_NOISE.gap_motion((0.6, 0.0))
    assert mean == pytest.approx(start.x + 0.3, abs=1e-9)      # the kernels' mean is exact
    assert sd == pytest.approx(sigma_xy, rel=0.05)             # a truncated Gaussian: within a few percent
    assert b.sum(axis=(0, 1))[east] == pytest.approx(1.0)      # no turn asked, no turn noise: heading kept


def test_a_particle_filters_gap_has_the_same_mean_and_spread():
    from beliefbot.localization.mcl import MclConfig, ParticleFilter

    pf = ParticleFilter(EMPTY, POINT_ROBOT, rng=np.random.default_rng(4), motion=NO_TURN_NOISE,
                        config=MclConfig(20000, 20000))
    start = Pose(1.5, 2.5, math.pi / 2)   # heading north: the motion goes along +y
    pf.set_pose(start, PoseSpread(1e-6, 1e-9))
    pf.predict_gap((0.6, 0.0))
    _, sigma_xy, _ = NO_TURN_NOISE.gap_motion((0.6, 0.0))
    w = pf.weights
    assert np.average(pf.y, weights=w) == pytest.approx(start.y + 0.3, abs=4 * sigma_xy / math.sqrt(20000))
    assert math.sqrt(np.average((pf.x - start.x) ** 2, weights=w)) == pytest.approx(sigma_xy, rel=0.03)
