import dataclasses
import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import BeamSensor, GaussianSensor, GridFilter, LocalizationError, MotionModel, PoseGrid
from beliefbot.localization import filter as filter_module
from beliefbot.localization import selective as selective_module
from beliefbot.localization.filter_reference import correct_reference, predict_reference
from beliefbot.localization.metrics import normalized_entropy
from beliefbot.localization.motion import MotionKernels
from beliefbot.localization.ranges import RangeBins, expected_range_bins, expected_ranges
from beliefbot.localization.sensor import LOG_FLOOR, quantize_ranges, reading_factors
from beliefbot.maps import PIONEER_3DX, Pose, load_map, robot_type

TUTORIAL = load_map("tutorial")
#: the p3dx's full ring of sixteen sonars
P3DX_16 = robot_type("p3dx").geometry


def random_table(grid, rng):
    return rng.uniform(0.1, 5.6, grid.shape + (grid.geometry.n_sonars,)).astype(np.float32)


def assert_same_filters(a: GridFilter, b: GridFilter):
    assert_allclose(a.belief, b.belief, rtol=1e-9, atol=1e-15)
    assert a.best_indices() == b.best_indices()


# -- the fast filter against the reference ---------------------------------------------------

@pytest.mark.parametrize("shape, sensor, threads", [
    ((13, 9, 11), GaussianSensor(0.5), 1),
    ((13, 9, 11), GaussianSensor(0.2, 0.05), 2),
    ((20, 20, 20), BeamSensor(), 2),
    ((7, 16, 5), GaussianSensor([0.3, 0.4, 0.5, 0.6, 0.3, 0.4, 0.5, 0.6]), 3),
    ((30, 24, 36), GaussianSensor(0.5), 2),
])
def test_fast_filter_matches_the_reference_on_random_tables(rng, shape, sensor, threads):
    grid = PoseGrid(TUTORIAL, *shape)
    table = random_table(grid, rng)
    motion = MotionModel(jump_probability=0.01)
    fast = GridFilter(grid, table, motion=motion, sensor=sensor, threads=threads)
    ref = GridFilter(grid, table, motion=motion, sensor=sensor, backend="numpy")
    fast.set_pose(Pose(1.5, 1.2, 0.4), (0.5, 0.8))
    ref.set_pose(Pose(1.5, 1.2, 0.4), (0.5, 0.8))
    for step in range(8):
        delta = Pose(*rng.normal(0, [0.25, 0.08, 0.6]))
        reading = rng.uniform(0, 5.2, 8)
        fast.predict(delta)
        ref.predict(delta)
        if step == 3:  # reading the belief between predict and correct runs the predict alone
            assert_same_filters(fast, ref)
        if step == 5:  # two predicts in a row
            fast.predict(delta)
            ref.predict(delta)
        cf, cr = fast.correct(reading), ref.correct(reading)
        assert cf.degenerate is cr.degenerate is False
        assert cf.log_evidence == pytest.approx(cr.log_evidence, rel=1e-12)
        assert cf.lost_mass == pytest.approx(cr.lost_mass, abs=1e-12)
        assert_same_filters(fast, ref)
    assert_allclose(fast.likelihood(), ref.likelihood(), rtol=1e-12, atol=1e-300)
    assert fast.best_pose() == ref.best_pose()


def test_one_thread_or_several_give_the_same_bits(rng):
    """The chunks of x rows of an update run on one thread or on several: the result must not
    depend on how many."""
    grid = PoseGrid(TUTORIAL, 64, 64, 56)
    table = random_table(grid, rng)
    filters = [GridFilter(grid, table, threads=n) for n in (1, 2, 3)]
    assert [f.threads for f in filters] == [1, 2, 3]
    for _ in range(3):
        delta, reading = Pose(*rng.normal(0, [0.2, 0.05, 0.3])), rng.uniform(0, 5, 8)
        got = []
        for f in filters:
            f.predict(delta)
            got.append(f.correct(reading))
        assert got[0] == got[1] == got[2]
        for f in filters[1:]:
            np.testing.assert_array_equal(filters[0].belief, f.belief)


def test_the_default_thread_count_is_set_by_the_grid_the_cores_and_the_environment(rng, monkeypatch):
    """No timing: one thread below PARALLEL_MIN_CELLS, else one per two of the cores this
    process may use, from one to two; BELIEFBOT_FILTER_THREADS overrides that, and an explicit
    ``threads`` overrides both."""
    monkeypatch.delenv("BELIEFBOT_FILTER_THREADS", raising=False)
    small = PoseGrid(TUTORIAL, 20, 20, 20)                 # 8,000 cells
    large = PoseGrid(TUTORIAL, 64, 64, 56)                 # 229,376 cells
    assert small.size < filter_module.PARALLEL_MIN_CELLS <= large.size
    for cores, want in (({0}, 1), ({0, 1}, 1), ({0, 1, 2}, 1), ({0, 1, 2, 3}, 2), (set(range(8)), 2)):
        monkeypatch.setattr(filter_module.os, "sched_getaffinity", lambda pid, c=cores: c)
        assert filter_module.default_threads(small) == 1
        assert filter_module.default_threads(large) == want
    table = random_table(large, rng)
    assert GridFilter(large, table).threads == 2
    monkeypatch.setenv("BELIEFBOT_FILTER_THREADS", "3")
    assert filter_module.default_threads(small) == 3
    assert GridFilter(large, table).threads == 3
    assert GridFilter(large, table, threads=1).threads == 1
    for bad in ("0", "two", ""):
        monkeypatch.setenv("BELIEFBOT_FILTER_THREADS", bad)
        with pytest.raises(LocalizationError, match=f"BELIEFBOT_FILTER_THREADS={bad!r}: expected a positive integer"):
            GridFilter(large, table)


def test_fast_filter_matches_the_reference_with_large_motions(rng):
    grid = PoseGrid(TUTORIAL, 40, 40, 12)
    table = random_table(grid, rng)
    fast, ref = (GridFilter(grid, table, backend=b) for b in ("numba", "numpy"))
    for delta in (Pose(1.4, 0.0, 0.0), Pose(-0.3, 1.1, 2.5), Pose(0.0, 0.0, -3.0), Pose(2.0, -2.0, 0.1)):
        reading = rng.uniform(0, 5, 8)
        fast.predict(delta)
        ref.predict(delta)
        fast.correct(reading)
        ref.correct(reading)
        assert_same_filters(fast, ref)


def test_reference_predict_is_the_sum_over_every_source_cell(rng):
    """predict_reference against the motion model written as one loop over sources and taps."""
    grid = PoseGrid(TUTORIAL, 6, 5, 7)
    free = grid.free
    n_free = int(free.sum()) * grid.ntheta
    b = rng.random(grid.shape) * free[:, :, None]
    b /= b.sum()
    k = MotionModel(jump_probability=0.05).kernels(Pose(0.6, -0.4, 1.1), grid)
    got, lost = predict_reference(b, k, free, n_free)
    moved = np.zeros(grid.shape)
    for (i, j, t), mass in np.ndenumerate(b):
        for (a, wa), (c, wc), (e, we) in itertools.product(enumerate(k.x_weights[t]), enumerate(k.y_weights[t]),
                                                            enumerate(k.theta_weights)):
            ii, jj = i + k.x_base[t] + a, j + k.y_base[t] + c
            if 0 <= ii < grid.nx and 0 <= jj < grid.ny:
                moved[ii, jj, (t + k.theta_base + e) % grid.ntheta] += mass * wa * wc * we
    moved *= free[:, :, None]
    expected = 0.95 * moved + 0.05 / n_free * free[:, :, None]
    assert_allclose(got, expected / expected.sum(), rtol=1e-12)
    assert lost == pytest.approx(1 - moved.sum())


def test_reference_correct_is_bayes_rule_cell_by_cell(rng):
    grid = PoseGrid(TUTORIAL, 5, 4, 3)
    b = rng.random(grid.shape)
    b /= b.sum()
    table_q = rng.integers(0, 256, grid.shape + (8,)).astype(np.uint8)
    factors = rng.random((8, 256))
    got, sums = correct_reference(b, table_q, factors)
    expected = np.zeros(grid.shape)
    for idx in np.ndindex(grid.shape):
        expected[idx] = b[idx] * math.prod(factors[i, table_q[idx][i]] for i in range(8))
    assert sums.evidence == pytest.approx(expected.sum())
    assert_allclose(got, expected / expected.sum(), rtol=1e-12)


# -- behaviour on a realistic table ----------------------------------------------------------

@pytest.fixture(scope="module")
def tutorial_table():
    grid = PoseGrid(TUTORIAL, 20, 20, 24)
    return grid, expected_ranges(TUTORIAL, grid, PIONEER_3DX, cache=False)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_standing_robot_sharpens_its_belief_with_every_reading(tutorial_table, backend):
    """The lab's question: repeated corrects of the same reading, from the uniform belief."""
    grid, table = tutorial_table
    filt = GridFilter(grid, table, backend=backend)
    truth = (5, 10, 12)
    reading = table[truth]
    n = int(grid.free.sum()) * grid.ntheta
    entropies = [normalized_entropy(filt.belief, n)]
    for _ in range(12):
        assert not filt.correct(reading).degenerate
        entropies.append(normalized_entropy(filt.belief, n))
    assert entropies[0] == pytest.approx(1.0)
    assert np.all(np.diff(entropies) < 0)
    assert entropies[-1] < 0.05
    assert filt.best_indices() == truth


def test_a_standing_robot_with_motion_noise_settles_above_certainty(tutorial_table):
    grid, table = tutorial_table
    n = int(grid.free.sum()) * grid.ntheta
    reading = table[5, 10, 12]
    pure = GridFilter(grid, table)
    noisy = GridFilter(grid, table)
    entropies = []
    for _ in range(30):
        pure.correct(reading)
        noisy.predict(Pose(0, 0, 0))
        noisy.correct(reading)
        entropies.append(normalized_entropy(noisy.belief, n))
    # pure repetition heads for certainty; motion noise and jumps hold the belief at a fixed point
    assert normalized_entropy(pure.belief, n) < 1e-6 and pure.belief.max() > 0.99999
    assert abs(entropies[-1] - entropies[-2]) < 1e-6
    assert entropies[-1] > 0.004 and noisy.belief.max() < 0.995


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_the_filter_follows_a_robot_driving_through_the_tutorial_world(tutorial_table, backend, rng):
    grid, table = tutorial_table
    filt = GridFilter(grid, table, backend=backend)
    pose = Pose(0.8, 2.2, 0.0)
    path = [Pose(0.25, 0, 0)] * 6 + [Pose(0, 0, math.pi / 2)] + [Pose(0.2, 0, 0)] * 5
    filt.correct(table[grid.pose_to_indices(pose)] + rng.normal(0, 0.05, 8))
    for delta in path:
        pose = pose @ delta
        filt.predict(delta)
        filt.correct(np.clip(table[grid.pose_to_indices(pose)] + rng.normal(0, 0.05, 8), 0, 5))
    best = filt.best_pose()
    assert best.distance_to(pose) < 0.3 and best.angle_to(pose) < 0.3


# -- degenerate cases ------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_an_impossible_reading_leaves_the_prediction_and_says_so(backend):
    grid = PoseGrid(TUTORIAL, 12, 12, 8)
    table = np.full(grid.shape + (8,), 0.5, dtype=np.float32)
    sensor = GaussianSensor(0.05)
    filt = GridFilter(grid, table, sensor=sensor, backend=backend)
    only_motion = GridFilter(grid, table, sensor=sensor, backend=backend)
    for f in (filt, only_motion):
        f.set_pose(Pose(1.2, 1.2, 0.0), (0.3, 0.3))
        f.predict(Pose(0.2, 0.0, 0.1))
    c = filt.correct(np.full(8, 5.0))  # 90 sigma from every cell's expectation
    assert c.degenerate and filt.degenerate
    b = filt.belief
    assert np.isfinite(b).all() and b.sum() == pytest.approx(1.0)
    assert_allclose(b, only_motion.belief)
    # every cell expects the same ranges, so the evidence is the table's entry, in log space
    lut = sensor.log_lut(8, 5.0)
    e, o = quantize_ranges(0.5, 5.0), quantize_ranges(5.0, 5.0)
    assert c.log_evidence == pytest.approx(8 * lut[0, e, o])
    assert c.log_evidence == pytest.approx(8 * LOG_FLOOR)  # floored, finite
    # an ordinary reading afterwards is used again
    assert not filt.correct(np.full(8, 0.5)).degenerate
    assert not filt.degenerate


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_all_mass_driven_into_a_wall_without_jumps_starts_over(backend):
    grid = PoseGrid(TUTORIAL, 12, 12, 8)
    table = np.full(grid.shape + (8,), 1.0, dtype=np.float32)
    motion = MotionModel(trans_per_m=0, sigma_xy_floor_m=0, jump_probability=0.0)
    filt = GridFilter(grid, table, motion=motion, backend=backend)
    filt.set_pose(Pose(0.6, 2.5, 0.0), (0, 0))
    filt.predict(Pose(-3.0, 0, 0))  # straight through the west wall
    c = filt.correct(np.full(8, 1.0))
    assert c.lost_mass == pytest.approx(1.0) and not c.degenerate
    b = filt.belief
    free = grid.free
    assert_allclose(b[free], 1 / (free.sum() * grid.ntheta))


def test_the_flushed_tail_never_makes_nan_after_many_sharp_readings(tutorial_table):
    grid, table = tutorial_table
    filt = GridFilter(grid, table, sensor=GaussianSensor(0.02), motion=MotionModel(jump_probability=0))
    for i in range(10):
        filt.predict(Pose(0.0, 0.0, 0.0))
        filt.correct(table[5, 10, 12])
        b = filt.belief
        assert np.isfinite(b).all() and b.sum() == pytest.approx(1.0)


# -- set_pose, reset, estimates, validation --------------------------------------------------

@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_set_pose_and_reset(backend):
    grid = PoseGrid(TUTORIAL, 20, 20, 16)
    filt = GridFilter(grid, np.ones(grid.shape + (8,), dtype=np.float32), backend=backend)
    filt.set_pose(Pose(1.1, 1.6, 0.7), (0.0, 0.0))
    b = filt.belief
    assert b.max() == 1.0 and filt.best_indices() == grid.pose_to_indices(Pose(1.1, 1.6, 0.7))
    filt.set_pose(Pose(1.1, 1.6, 0.7), (0.3, 0.2))
    b = filt.belief
    assert filt.best_indices() == grid.pose_to_indices(Pose(1.1, 1.6, 0.7))
    assert b.max() < 0.1 and b.sum() == pytest.approx(1.0)
    filt.set_pose(Pose(2.55, 1.0, 0.0), (0.0, 0.0))  # inside the thin wall: the nearest free cells
    ix, iy, _ = filt.best_indices()
    assert grid.free[ix, iy] and abs(grid.xs[ix] - 2.55) < 0.55
    with pytest.raises(LocalizationError, match="outside the map"):
        filt.set_pose(Pose(7.0, 1.0, 0.0))
    with pytest.raises(LocalizationError, match="non-negative sigmas"):
        filt.set_pose(Pose(1.0, 1.0, 0.0), (-1.0, 0.1))
    filt.reset_uniform()
    free = grid.free
    assert_allclose(filt.belief[free], 1 / (free.sum() * grid.ntheta))
    assert (filt.belief[~free] == 0).all()
    # ties go to the first occupiable cell in [ix, iy, itheta] order
    first = np.argwhere(free)[0]
    assert filt.best_indices() == (first[0], first[1], 0)
    with np.errstate(divide="ignore"):
        assert_allclose(filt.log_belief, np.log(filt.belief))
    assert np.isneginf(filt.log_belief[~free]).all()


def test_likelihood_before_and_after_a_reading(tutorial_table):
    grid, table = tutorial_table
    filt = GridFilter(grid, table)
    assert_allclose(filt.likelihood(), np.broadcast_to(grid.free[:, :, None], grid.shape))
    reading = table[5, 10, 12]
    filt.correct(reading)
    lik = filt.likelihood()
    assert lik.max() == 1.0 and lik[5, 10, 12] == 1.0
    factors, _ = reading_factors(GaussianSensor(0.5).log_lut(8, 5.0), quantize_ranges(reading, 5.0))
    q = quantize_ranges(table[3, 4, 5], 5.0)
    assert lik[3, 4, 5] == pytest.approx(np.prod(factors[np.arange(8), q]))


def test_bad_construction_and_readings():
    grid = PoseGrid(TUTORIAL, 6, 6, 4)
    good = np.ones(grid.shape + (8,), dtype=np.float32)
    with pytest.raises(LocalizationError, match=r"table of shape \(6, 6, 4\); the grid .* needs \(6, 6, 4, 8\)"):
        GridFilter(grid, good[..., 0])
    with pytest.raises(LocalizationError, match="finite non-negative"):
        GridFilter(grid, np.where(good > 0, np.nan, good))
    with pytest.raises(LocalizationError, match="backend 'cuda'"):
        GridFilter(grid, good, backend="cuda")
    with pytest.raises(LocalizationError, match="threads=0: expected a positive integer or None"):
        GridFilter(grid, good, threads=0)
    with pytest.raises(LocalizationError, match="field 'bias_m' has 2 values; the robot has 8 sonars"):
        GridFilter(grid, good, sensor=GaussianSensor(0.5, [0.1, 0.2]))
    with pytest.raises(LocalizationError, match=r"range bins uint8 \(4, 6, 6, 7\) up to 5.0 m; the grid .* needs uint8 \(4, 6, 6, 8\)"):
        GridFilter(grid, RangeBins(np.zeros((4, 6, 6, 7), dtype=np.uint8), 5.0))
    with pytest.raises(LocalizationError, match="selective updates need backend='numba'"):
        GridFilter(grid, good, backend="numpy", selective=True)
    filt = GridFilter(grid, good)
    with pytest.raises(LocalizationError, match=r"reading of shape \(7,\); expected \(8,\)"):
        filt.correct(np.ones(7))
    with pytest.raises(LocalizationError, match="expected finite ranges"):
        filt.correct(np.array([1, 1, 1, np.nan, 1, 1, 1, 1.0]))
    no_room = dataclasses.replace(PIONEER_3DX, radius=10.0)
    with pytest.raises(LocalizationError, match="no cell of the grid can hold the robot"):
        GridFilter(PoseGrid(TUTORIAL, 6, 6, 4, geometry=no_room), good)


def test_fewer_than_eight_sonars_work_in_both_backends(rng):
    five = dataclasses.replace(PIONEER_3DX, sonars=PIONEER_3DX.sonars[:5])
    grid = PoseGrid(TUTORIAL, 10, 10, 6, geometry=five)
    table = rng.uniform(0.1, 5, grid.shape + (5,)).astype(np.float32)
    fast, ref = (GridFilter(grid, table, backend=b) for b in ("numba", "numpy"))
    for _ in range(3):
        reading = rng.uniform(0, 5, 5)
        fast.predict(Pose(0.2, 0, 0.3))
        ref.predict(Pose(0.2, 0, 0.3))
        fast.correct(reading)
        ref.correct(reading)
        assert_same_filters(fast, ref)
    assert_allclose(fast.likelihood(), ref.likelihood(), rtol=1e-12)


def test_identity_kernels_leave_the_belief_alone(rng):
    grid = PoseGrid(TUTORIAL, 8, 8, 6)
    free = grid.free
    b = rng.random(grid.shape) * free[:, :, None]
    b /= b.sum()
    got, lost = predict_reference(b, MotionKernels.identity(grid), free, int(free.sum()) * 6)
    assert_allclose(got, b, rtol=1e-14)
    assert lost == pytest.approx(0.0)


# -- any ring ----------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry", [P3DX_16, dataclasses.replace(P3DX_16, sonars=P3DX_16.sonars[:12])],
                         ids=["16 sonars", "12 sonars"])
@pytest.mark.parametrize("threads", [1, 2])
def test_the_fast_filter_matches_the_reference_for_rings_of_more_than_eight(rng, geometry, threads):
    grid = PoseGrid(TUTORIAL, 14, 11, 12, geometry=geometry)
    n = geometry.n_sonars
    table = random_table(grid, rng)
    sensor = GaussianSensor(list(np.linspace(0.3, 0.7, n)))
    fast = GridFilter(grid, table, sensor=sensor, threads=threads)
    ref = GridFilter(grid, table, sensor=sensor, backend="numpy")
    for f in (fast, ref):
        f.set_pose(Pose(1.5, 1.2, 0.4), (0.6, 0.8))
    for _ in range(5):
        delta, reading = Pose(*rng.normal(0, [0.25, 0.08, 0.6])), rng.uniform(0, 5.2, n)
        for f in (fast, ref):
            f.predict(delta)
        cf, cr = fast.correct(reading), ref.correct(reading)
        assert cf.log_evidence == pytest.approx(cr.log_evidence, rel=1e-12)
        assert cf.lost_mass == pytest.approx(cr.lost_mass, abs=1e-12)
        assert_same_filters(fast, ref)
    assert_allclose(fast.likelihood(), ref.likelihood(), rtol=1e-12, atol=1e-300)
    # the likelihood of one cell, by hand: the product over all n sonars
    factors, _ = reading_factors(sensor.log_lut(n, 5.0), quantize_ranges(reading, 5.0))
    q = quantize_ranges(table[3, 4, 5], 5.0)
    assert fast.likelihood()[3, 4, 5] == pytest.approx(np.prod(factors[np.arange(n), q]), rel=1e-12)


def test_a_filter_from_range_bins_is_the_filter_from_the_float_table(tmp_path, monkeypatch, rng):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path))
    grid = PoseGrid(TUTORIAL, 17, 13, 10)
    from_table = GridFilter(grid, expected_ranges(TUTORIAL, grid, cache=False))
    from_bins = GridFilter.for_grid(grid)
    for _ in range(3):
        delta, reading = Pose(*rng.normal(0, [0.2, 0.05, 0.3])), rng.uniform(0, 5, 8)
        for f in (from_table, from_bins):
            f.predict(delta)
            f.correct(reading)
        np.testing.assert_array_equal(from_table.belief, from_bins.belief)


# -- selective updates -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A simulated run in the tutorial world, recorded through behaviors.runs, kidnapped at step 160.

    On the gentle ring, where the beam model's belief concentrates enough (all but 1e-6 of the
    mass in a window) for selective updates to engage most of the time; on the realistic ring
    they engaged in 10 of 61 updates of the same run, too few to test them."""
    from beliefbot.behaviors.runs import RunConfig, run
    from beliefbot.robot import read_log
    out = tmp_path_factory.mktemp("recorded")
    run(RunConfig(robot="sim:tutorial?sonar=gentle", grid=(20, 20, 20), steps=300, seed=3, kidnap_at=160, video=False,
                  progress=False), out)
    return read_log(out / "log.jsonl")


def _replay(log, filters, every=5):
    """Feed the log's odometry and sonar to each filter as the brain does (an update every
    ``every`` steps); yields (update index, step record) after each update."""
    last = None
    for n, step in enumerate(log.steps):
        if n % every:
            continue
        delta = Pose(0, 0, 0) if last is None else step.odometry.relative_to(last)
        last = step.odometry
        for f in filters:
            if n:
                f.predict(delta)
            f.correct(step.sonar)
        yield n // every, step


def test_selective_updates_stay_within_total_variation_001_of_full_ones_and_find_a_kidnapped_robot(recorded_run):
    grid = PoseGrid(TUTORIAL, 100, 100, 36)
    table = expected_range_bins(TUTORIAL, grid)
    sensor = BeamSensor()
    full = GridFilter(grid, table, sensor=sensor, selective=False)
    selective = GridFilter(grid, table, sensor=sensor, selective=True)
    kidnap_step = 160
    worst, modes, errors = 0.0, [], []
    for update, step in _replay(recorded_run, (full, selective)):
        tv = 0.5 * float(np.abs(full.belief - selective.belief).sum())
        worst = max(worst, tv)
        modes.append((update, step.odometry, selective.selective_active))
        errors.append((update, selective.estimate().pose.distance_to(step.true_pose),
                       full.estimate().pose.distance_to(step.true_pose)))
        assert tv <= 0.01, f"update {update}: total variation {tv:.4f} from the full update"
    impl = selective._impl
    # it was selective most of the time, and went back to full updates when the robot moved under it
    assert impl.selective_updates > 0.4 * len(modes)  # (one update in SELECTIVE_FULL_EVERY is full)
    kidnap_update = kidnap_step // 5
    after = [active for u, _, active in modes if kidnap_update <= u < kidnap_update + 3]
    assert not all(after), "no full update after the kidnap"
    # both filters had the robot before the kidnap and have it again at the end
    before = [e for u, e, _ in errors if 10 <= u < kidnap_update]
    end = [(e, ef) for u, e, ef in errors if u >= len(modes) - 5]
    assert np.median(before) < 0.3
    assert all(e < 0.3 and ef < 0.3 for e, ef in end), end


def test_selective_updates_without_a_floor_are_the_reference_over_the_window(rng, monkeypatch):
    """With nothing left out of the window (no jumps, so no floor; the window and its cover
    hold every cell with mass, every heading slice with mass is active), a selective update is
    the plain predict + correct: the window's reach, source box and offsets are exact."""
    monkeypatch.setattr(selective_module, "SELECTIVE_ENTER", 0.0)
    monkeypatch.setattr(selective_module, "SELECTIVE_COVER", 0.0)
    grid = PoseGrid(TUTORIAL, 90, 90, 24)  # below SELECTIVE_MIN_CELLS: selective is forced
    motion = MotionModel(jump_probability=0.0)
    n_sonars = grid.geometry.n_sonars
    free = grid.free
    n_free = int(free.sum()) * grid.ntheta
    selective_seen = 0
    for trial in range(3):
        table = random_table(grid, rng)
        table_q = quantize_ranges(table, grid.geometry.max_range)
        filt = GridFilter(grid, table, motion=motion, selective=True)
        log_lut = filt.sensor.log_lut(n_sonars, grid.geometry.max_range)
        # one cell in the open left half of the room (x 0.7-1.9 m, y 0.7-3.4 m), so that the first
        # motions keep mass on the map: the belief is exactly zero outside the blob they spread
        ix, iy = int(rng.integers(12, 34)), int(rng.integers(12, 61))
        assert free[ix, iy]
        filt.set_pose(grid.indices_to_pose(ix, iy, int(rng.integers(grid.ntheta))), (0, 0))
        filt.correct(rng.uniform(0, 5, n_sonars))
        for update in range(10):
            before = filt.belief
            delta = Pose(*rng.normal(0, [0.15, 0.05, 0.3]))
            reading = rng.uniform(0, 5, n_sonars)
            count = filt.selective_updates
            filt.predict(delta)
            got = filt.correct(reading)
            after = filt.belief
            predicted, lost = predict_reference(before, motion.kernels(delta, grid), free, n_free)
            factors, log_peak = reading_factors(log_lut, quantize_ranges(reading, grid.geometry.max_range))
            want, sums = correct_reference(predicted, table_q, factors)
            assert not got.degenerate and not sums.degenerate
            if filt.selective_updates == count:
                continue  # a full update (one in SELECTIVE_FULL_EVERY, or the window outgrew its limit)
            selective_seen += 1
            w = filt._impl._win
            xs, ys = w.box.xy()
            # the window is the reference to 1e-12, and nothing outside it holds mass
            assert np.abs(after[xs, ys] - want[xs, ys]).max() <= 1e-12, (trial, update)
            outside = np.ones(free.shape, dtype=bool)
            outside[xs, ys] = False
            assert want[outside].sum() <= 1e-12 and after[outside].max() <= 1e-12
            # the masses add up: the window and the floor make one, the lost mass and the evidence
            # are the reference's
            n_out = n_free - int(free[xs, ys].sum()) * grid.ntheta
            assert w.values.sum() + w.floor * n_out == pytest.approx(1.0, abs=1e-12)
            assert after.sum() == pytest.approx(1.0, abs=1e-12)
            assert got.lost_mass == pytest.approx(lost, abs=1e-12)
            assert got.log_evidence == pytest.approx(math.log(sums.evidence) + log_peak, rel=1e-12)
    assert selective_seen >= 15  # of 30 updates


@pytest.mark.parametrize("block", [1, 2, 3])
def test_a_cover_box_holds_all_but_the_mass_left_out_and_at_least_the_fewest_blocks_that_do(rng, block):
    for trial in range(20):
        marg = np.exp(rng.normal(0.0, 6.0, (23, 17))) * (rng.random((23, 17)) < 0.7)
        marg /= marg.sum()
        leave_out = 10.0 ** rng.uniform(-9, -1)
        box = selective_module.cover_box(marg, leave_out, block)
        inside = np.zeros(marg.shape, dtype=bool)
        inside[box.x0:box.x1, box.y0:box.y1] = True
        assert marg[~inside].sum() <= leave_out * (1 + 1e-12)
        # brute force: the fewest blocks holding all but leave_out, largest first, lie in the box
        bx, by = -(-23 // block), -(-17 // block)
        coarse = np.zeros((bx * block, by * block))
        coarse[:23, :17] = marg
        coarse = coarse.reshape(bx, block, by, block).sum(axis=(1, 3))
        order = np.argsort(coarse.ravel())[::-1]
        n = int(np.searchsorted(np.cumsum(coarse.ravel()[order]), 1.0 - leave_out)) + 1
        for i in order[:n]:
            ix, iy = divmod(int(i), by)
            assert box.x0 <= ix * block and min(23, (ix + 1) * block) <= box.x1
            assert box.y0 <= iy * block and min(17, (iy + 1) * block) <= box.y1
    assert selective_module.cover_box(np.zeros((4, 4)), 1e-6, 1) is None


def test_selective_updates_of_a_concentrated_belief_touch_only_its_window(rng):
    grid = PoseGrid(TUTORIAL, 100, 100, 36)
    table = expected_range_bins(TUTORIAL, grid)
    filt = GridFilter(grid, table, selective=True)
    pose = Pose(1.2, 2.3, 0.3)
    filt.set_pose(pose, (0.05, 0.05))
    ix, iy, it = grid.pose_to_indices(pose)
    reading = table.bins[it, ix, iy] * (5.0 / 255)
    filt.correct(reading)
    assert filt.selective_active
    box = filt._impl._win.box
    assert box.area < 0.05 * grid.nx * grid.ny
    before = filt.belief
    filt.predict(Pose(0.05, 0.0, 0.0))
    filt.correct(reading)
    after = filt.belief
    # outside the window (grown by the kernel's reach) every occupiable cell holds one floor value
    outside = np.ones((grid.nx, grid.ny), dtype=bool)
    outside[max(0, box.x0 - 4):box.x1 + 4, max(0, box.y0 - 4):box.y1 + 4] = False
    floor = after[outside & grid.free]
    assert floor.max() == floor.min() and floor.max() < 1e-7
    assert after.sum() == pytest.approx(1.0) and before.sum() == pytest.approx(1.0)
