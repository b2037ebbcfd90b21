import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.behaviors.runs import ReplaySettings, RunConfig, replay, run
from beliefbot.localization import GaussianSensor, GridFilter, LocalizationError, MotionModel, PoseGrid
from beliefbot.localization.mcl import (MclConfig, ParticleFilter, adaptive_count, kld_count, low_variance_indices,
                                        sample_motion)
from beliefbot.localization.particles_render import render_particle_frame
from beliefbot.localization.ranges import expected_ranges, ranges_at_poses
from beliefbot.localization.render import panel_view, render_frame, zoom_view
from beliefbot.localization.sensor import BeamSensor, quantize_ranges, reading_factors, sensor_model_from_spec
from beliefbot.maps import PIONEER_3DX, Pose, load_map
from beliefbot.tools.cli import main

TUTORIAL = load_map("tutorial")


def cell_centres(grid):
    """Every free cell centre of the grid, all headings: (ix, iy, it) index arrays and x, y, theta."""
    ix, iy, it = np.nonzero(np.broadcast_to(grid.free[:, :, None], grid.shape))
    return (ix, iy, it), grid.xs[ix], grid.ys[iy], grid.thetas[it]


# -- the sensor model: the grid's Pr(o|s) at the grid's cell centres ----------------------------

@pytest.mark.parametrize("sensor, backend", [(GaussianSensor(0.5), "numba"), (BeamSensor(), "numba"),
                                             (GaussianSensor(0.2, 0.05), "numpy")])
def test_particle_weights_are_the_grids_likelihood_at_cell_centres(rng, sensor, backend):
    grid = PoseGrid(TUTORIAL, 20)
    table = expected_ranges(TUTORIAL, grid, cache=False)
    gf = GridFilter(grid, table, sensor=sensor)
    pf = ParticleFilter(TUTORIAL, rng=rng, sensor=sensor, backend=backend)
    (ix, iy, it), x, y, theta = cell_centres(grid)
    pf.set_particles(x, y, theta)
    truth = Pose(1.2, 1.4, 0.7)
    reading = np.clip(ranges_at_poses(TUTORIAL, np.array([truth.to_list()]))[0] + rng.normal(0, 0.1, 8), 0, 5)
    gf.correct(reading)
    factors, _ = reading_factors(sensor.log_lut(8, PIONEER_3DX.max_range), quantize_ranges(reading, 5.0))
    bins, lik = pf.cast_and_weigh(factors)
    grid_bins = quantize_ranges(table[ix, iy, it], PIONEER_3DX.max_range)
    # the grid's table (float32, another formula) and the exact casts land in the same bin but
    # for ranges right on a bin edge: never more than one bin apart, and almost never apart
    diff = np.abs(bins.astype(int) - grid_bins.astype(int))
    assert diff.max() <= 1
    same = (diff == 0).all(axis=1)
    assert same.mean() > 0.99
    assert_allclose(lik[same], gf.likelihood()[ix, iy, it][same], rtol=1e-12, atol=1e-300)


def test_fast_casts_match_the_numpy_reference(rng):
    fast = ParticleFilter(TUTORIAL, rng=np.random.default_rng(1), config=MclConfig(500, 2000))
    ref = ParticleFilter(TUTORIAL, rng=np.random.default_rng(1), config=MclConfig(500, 2000), backend="numpy")
    x, y, t = fast.x, fast.y, fast.theta
    ref.set_particles(x, y, t)
    factors, _ = reading_factors(GaussianSensor(0.5).log_lut(8, 5.0), rng.integers(0, 256, 8).astype(np.uint8))
    bf, lf = fast.cast_and_weigh(factors)
    br, lr = ref.cast_and_weigh(factors)
    assert np.abs(bf.astype(int) - br.astype(int)).max() <= 1
    same = (bf == br).all(axis=1)
    assert same.mean() > 0.99
    assert_allclose(lf[same], lr[same], rtol=1e-12)


def test_the_estimate_is_the_heavier_cluster_and_its_spread(rng):
    pf = ParticleFilter(TUTORIAL, rng=rng, config=MclConfig(100, 100))
    a = rng.normal([1.0, 1.0, 0.5], [0.05, 0.08, 0.05], (3000, 3))
    b = rng.normal([4.0, 3.5, -2.0], [0.05, 0.05, 0.05], (1000, 3))
    p = np.concatenate([a, b])
    pf.set_particles(p[:, 0], p[:, 1], p[:, 2], np.r_[np.full(3000, 1.0), np.full(1000, 2.5)])
    e = pf.estimate()
    # b weighs 2500 against a's 3000: a wins
    assert e.pose.distance_to(Pose(1.0, 1.0, 0.5)) < 0.01
    assert e.mass == pytest.approx(3000 / 5500, abs=0.01)
    assert_allclose(np.sqrt(np.diag(e.cov)), [0.05, 0.08, 0.05], rtol=0.1)
    assert pf.best_pose() == e.pose


# -- the motion model against the grid's kernels ---------------------------------------------------

@pytest.mark.parametrize("delta", [Pose(0.3, 0.05, 0.4), Pose(0.0, 0.0, -1.2), Pose(-0.15, 0.0, 0.0)])
def test_motion_samples_have_the_grid_kernels_mean_and_spread(delta):
    motion = MotionModel()
    # cells small enough that the kernels' variance is the model's, not the interpolation's
    grid = PoseGrid(TUTORIAL, 100, 100, 72)
    kernels = motion.kernels(delta, grid)
    taps = lambda base, w: base + np.arange(w.shape[-1])  # noqa: E731
    n = 200_000
    rng = np.random.default_rng(7)
    for k in (0, 13, 40):
        x0, y0, t0 = 2.0, 2.0, grid.thetas[k]
        x, y, t = sample_motion(np.full(n, x0), np.full(n, y0), np.full(n, t0), delta, motion, rng)
        for samples, base, weights, cell in ((x - x0, kernels.x_base[k], kernels.x_weights[k], grid.dx),
                                             (y - y0, kernels.y_base[k], kernels.y_weights[k], grid.dy)):
            offsets = taps(base, weights) * cell
            mean = weights @ offsets
            var = weights @ (offsets - mean) ** 2
            assert samples.mean() == pytest.approx(mean, abs=5 * math.sqrt(var / n))
            assert samples.var() == pytest.approx(var, rel=0.03)
        offsets = taps(kernels.theta_base, kernels.theta_weights) * grid.dtheta
        mean = kernels.theta_weights @ offsets
        var = kernels.theta_weights @ (offsets - mean) ** 2
        turn = np.mod(t - t0 + math.pi, 2 * math.pi) - math.pi
        assert turn.mean() == pytest.approx(mean, abs=5 * math.sqrt(var / n))
        assert turn.var() == pytest.approx(var, rel=0.03)


def test_predict_jumps_at_the_models_rate_and_drops_particles_in_walls(rng):
    pf = ParticleFilter(TUTORIAL, rng=rng, motion=MotionModel(jump_probability=0.2), config=MclConfig(20000, 20000))
    pf.set_particles(np.full(20000, 1.5), np.full(20000, 1.5), np.zeros(20000))
    pf.predict(Pose(0.0, 0.0, 0.0))
    moved = np.hypot(pf.x - 1.5, pf.y - 1.5) > 0.5
    assert moved.mean() == pytest.approx(0.2 * 0.92, abs=0.02)  # jumps that land far from (1.5, 1.5)
    # driving 1.2 m east from x = 1.5 puts the particles in the wall at x = 2.5..2.6 (grown by the radius)
    pf.set_particles(np.full(1000, 1.5), np.full(1000, 1.5), np.zeros(1000))
    pf.predict(Pose(1.05, 0.0, 0.0))
    correction = pf.correct(np.full(8, 5.0))
    assert correction.lost_mass > 0.5


# -- resampling and KLD ---------------------------------------------------------------------------

def test_low_variance_resampling_keeps_the_weighted_mean(rng):
    m, n = 300, 10_000
    x = rng.normal(0, 2, m)
    w = rng.gamma(0.5, size=m)
    w /= w.sum()
    idx = low_variance_indices(w, n, rng)
    counts = np.bincount(idx, minlength=m)
    assert np.all((counts == np.floor(n * w)) | (counts == np.ceil(n * w)))
    assert x[idx].mean() == pytest.approx(w @ x, abs=m / n * np.abs(x).max())


def test_the_filter_resamples_only_when_the_sample_size_is_low(rng):
    pf = ParticleFilter(TUTORIAL, rng=rng, config=MclConfig(2000, 2000))
    truth = Pose(1.2, 1.4, 0.7)
    reading = ranges_at_poses(TUTORIAL, np.array([truth.to_list()]))[0]
    pf.set_particles(*rng.normal([1.2, 1.4, 0.7], 0.01, (2000, 3)).T)  # all explain it alike
    pf.correct(reading)
    assert pf.resamples == 0
    pf.reset_uniform()
    pf.correct(reading)  # most of a uniform sample does not: resampled
    assert pf.resamples == 1 and np.all(pf.weights == 1.0 / pf.n)


def test_kld_count_follows_the_chi_square_quantiles():
    # (k, chi-square 0.99 quantile with k - 1 degrees of freedom), from published tables
    for k, chi2 in ((2, 6.635), (11, 23.209), (101, 135.807)):
        assert kld_count(k, 0.05, 2.326) == pytest.approx(chi2 / (2 * 0.05), rel=0.01)
    assert kld_count(1, 0.05, 2.326) == 1


def test_kld_counts_stay_in_bounds_and_grow_with_spread(rng):
    config = MclConfig(min_particles=200, max_particles=20_000)
    counts = []
    for sigma in (0.02, 0.1, 0.2, 2.0):
        p = rng.normal([2.25, 2.25, 0.09], [sigma, sigma, sigma], (20_000, 3))  # mid-bin
        counts.append(adaptive_count(p[:, 0], p[:, 1], p[:, 2], config))
    assert counts[0] == 200  # one bin: the minimum
    assert counts[1] < counts[2] < counts[3]
    assert counts[3] == 20_000  # thousands of bins: the maximum


def test_the_count_adapts_as_the_filter_converges(rng):
    pf = ParticleFilter(TUTORIAL, rng=rng, config=MclConfig(300, 8000))
    truth = Pose(1.2, 1.4, 0.7)
    for _ in range(6):
        pf.predict(Pose(0.0, 0.0, 0.5))
        truth = truth @ Pose(0.0, 0.0, 0.5)
        pf.correct(ranges_at_poses(TUTORIAL, np.array([truth.to_list()]))[0])
    assert pf.estimate().pose.distance_to(truth) < 0.2
    assert 300 <= pf.n < 2000


# -- recovery, determinism -------------------------------------------------------------------------

def spin(pf, truth, updates, noise):
    """Turn on the spot ``updates`` times, reading noisy exact ranges; returns the position errors."""
    errors = []
    for _ in range(updates):
        delta = Pose(0.0, 0.0, 0.4)
        truth = truth @ delta
        pf.predict(delta)
        reading = ranges_at_poses(TUTORIAL, np.array([truth.to_list()]))[0] + noise.normal(0, 0.05, 8)
        pf.correct(np.clip(reading, 0, 5))
        errors.append(pf.best_pose().distance_to(truth))
    return errors


def relative_likelihood(pf: ParticleFilter, pose: Pose, reading: np.ndarray) -> float:
    """Pr(reading | pose) / the best any range could give, from the model's table by hand."""
    lut = pf._log_lut
    observed = quantize_ranges(reading, 5.0)
    nominal = quantize_ranges(ranges_at_poses(TUTORIAL, np.array([pose.to_list()]))[0], 5.0)
    rows = np.arange(len(observed))
    return math.exp(lut[rows, nominal, observed].sum() - lut[rows, :, observed].max(axis=1).sum())


def test_the_lost_posterior_is_the_two_state_chain_by_hand(rng):
    # particles all at q, scouts all at p, a reading taken at p: before it the chain is at 0, so
    # p_lost = prior u / (prior u + (1 - prior) e), prior = lost_prior, e and u the relative
    # likelihoods at q and at p; the particles' weights stay equal, so nothing resamples
    config = MclConfig(100, 100)
    pf = ParticleFilter(TUTORIAL, rng=rng, config=config)
    p, q = Pose(1.2, 1.5, 0.3), Pose(1.2, 1.9, 0.3)
    pf.set_particles(*(np.full(100, v) for v in q))
    pf.scouts = tuple(np.full(config.lost_samples, v) for v in p)
    reading = ranges_at_poses(TUTORIAL, np.array([p.to_list()]))[0]
    e, u = relative_likelihood(pf, q, reading), relative_likelihood(pf, p, reading)
    assert 1e-6 < e < 0.5 * u
    pf.correct(reading)
    prior = config.lost_prior
    assert pf.resamples == 0
    assert_allclose(pf.p_lost, prior * u / (prior * u + (1 - prior) * e), rtol=1e-9)
    # the next reading, with the chain's prior carried on: p + (1 - p) lost_prior
    before = pf.p_lost
    pf.scouts = tuple(np.full(config.lost_samples, v) for v in p)
    pf.correct(reading)
    prior = before + (1 - before) * config.lost_prior
    assert_allclose(pf.p_lost, prior * u / (prior * u + (1 - prior) * e), rtol=1e-9)


def test_a_lost_filter_draws_its_new_particles_from_the_scouts(rng):
    # the particles far from the robot, spread (so the reading makes their weights uneven and
    # they resample), the scouts on it: most new particles are scouts, and the chain,
    # handed over, returns to 0
    pf = ParticleFilter(TUTORIAL, rng=rng, motion=MotionModel(jump_probability=0.0), config=MclConfig(500, 500))
    robot = Pose(4.2, 3.6, 2.0)
    pf.set_pose(Pose(1.2, 1.5, 0.0), (0.2, 0.3))
    pf.scouts = tuple(np.full(pf.config.lost_samples, v) for v in robot)
    pf.correct(ranges_at_poses(TUTORIAL, np.array([robot.to_list()]))[0])
    assert pf.resamples == 1 and pf.p_lost == 0.0
    at_robot = np.hypot(pf.x - robot.x, pf.y - robot.y) < 1e-9
    assert at_robot.mean() > 0.8 and pf.injected == at_robot.sum()


NO_JUMPS = MotionModel(jump_probability=0.0)


def without_injection(pf: ParticleFilter, monkeypatch) -> ParticleFilter:
    """The lost hypothesis switched off: no particle is ever drawn from the scouts."""
    monkeypatch.setattr(pf, "_recovery", lambda evidence, factors: 0.0)
    return pf


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("motion", [MotionModel(), NO_JUMPS], ids=["jumps", "no-jumps"])
def test_a_kidnapped_robot_is_found_again(seed, motion):
    # with the motion model's jumps off too, the lost hypothesis alone finds it
    noise = np.random.default_rng(100 + seed)
    pf = ParticleFilter(TUTORIAL, rng=np.random.default_rng(seed), motion=motion, config=MclConfig(300, 3000))
    assert spin(pf, Pose(1.2, 1.5, 0.0), 30, noise)[-1] < 0.2
    errors = spin(pf, Pose(4.2, 3.6, 2.0), 40, noise)  # kidnapped 3.7 m away: the filter is not told
    assert max(errors[-5:]) < 0.3
    assert pf.injected > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_control_without_jumps_or_injection_stays_lost_after_a_kidnapping(seed, monkeypatch):
    # the same runs with neither: nothing puts a particle where the robot now is
    noise = np.random.default_rng(100 + seed)
    pf = without_injection(ParticleFilter(TUTORIAL, rng=np.random.default_rng(seed), motion=NO_JUMPS,
                                          config=MclConfig(300, 3000)), monkeypatch)
    assert spin(pf, Pose(1.2, 1.5, 0.0), 30, noise)[-1] < 0.2
    errors = spin(pf, Pose(4.2, 3.6, 2.0), 40, noise)
    assert min(errors) > 1.0
    assert pf.injected == 0


@pytest.fixture(scope="module")
def kidnapped_sim_log(tmp_path_factory):
    """A simulated run on the shipped defaults (the simulator's ray-traced sonars, not the
    filter's caster), kidnapped at step 150 of 300."""
    from beliefbot.robot import read_log
    out = tmp_path_factory.mktemp("mcl-sim")
    run(RunConfig(steps=300, seed=7, kidnap_at=150, video=False, progress=False), out)
    return read_log(out / "log.jsonl")


def replay_particles(log, pf, every):
    """The log's odometry and sonar through ``pf`` at the log's update rate: (step, error m) per update."""
    errors, last = [], None
    for n, step in enumerate(log.steps):
        if n % every:
            continue
        if last is not None:
            pf.predict(step.odometry.relative_to(last))
        last = step.odometry
        pf.correct(step.sonar)
        errors.append((n, pf.estimate().pose.distance_to(step.true_pose)))
    return errors


@pytest.mark.parametrize("recovery", [True, False], ids=["lost-hypothesis", "control"])
def test_a_kidnapped_robot_in_a_simulator_log_is_found_by_the_lost_hypothesis_only(kidnapped_sim_log, recovery,
                                                                              monkeypatch):
    from beliefbot.behaviors.filter_study import log_settings
    log = kidnapped_sim_log
    settings = log_settings(log)
    kidnap = next(n for n, step in enumerate(log.steps) if n and step.true_pose.distance_to(log.steps[n - 1].true_pose) > 0.5)
    # both arms weigh with one fixed, sharp model (the shipped calibration of this ring), not the
    # run's default: with a broad hit spread the cloud can drift back onto the robot by itself,
    # which says nothing about injection
    sensor = sensor_model_from_spec("calibrated")
    pf = ParticleFilter(TUTORIAL, log.header.geometry, rng=np.random.default_rng(3), sensor=sensor,
                        motion=settings.motion if recovery else NO_JUMPS, config=MclConfig(500, 5000))
    if not recovery:
        without_injection(pf, monkeypatch)
    errors = replay_particles(log, pf, settings.update_every)
    before = [e for n, e in errors if kidnap - 50 <= n < kidnap]
    after = [e for n, e in errors if n >= len(log.steps) - 50]
    assert max(before) < 0.3  # tracking before the kidnapping
    if recovery:
        assert max(after) < 0.3 and pf.injected > 0
    else:
        assert min(after) > 0.5 and pf.injected == 0


def test_the_same_seed_gives_the_same_particles():
    a, b = (ParticleFilter(TUTORIAL, rng=np.random.default_rng(5), config=MclConfig(200, 2000)) for _ in range(2))
    noise = np.random.default_rng(1)
    reading = np.clip(ranges_at_poses(TUTORIAL, np.array([[1.2, 1.5, 0.0]]))[0] + noise.normal(0, 0.05, 8), 0, 5)
    for pf in (a, b):
        for _ in range(4):
            pf.predict(Pose(0.05, 0.0, 0.3))
            pf.correct(reading)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.weights, b.weights)


def test_a_replay_reproduces_the_live_estimates_bit_for_bit(tmp_path):
    config = RunConfig(robot="sim:tutorial", steps=60, seed=4, filter="mcl", mcl=MclConfig(300, 2000),
                       video=False, progress=False, kidnap_at=None)
    live = run(config, tmp_path / "run")
    again = replay(tmp_path / "run" / "log.jsonl")
    assert [u.best_pose for u in again.updates] == [u.best_pose for u in live.updates]
    assert [u.quality for u in again.updates] == [u.quality for u in live.updates]
    # the log says which filter it was; replaying it with the grid gives other estimates
    grid = replay(tmp_path / "run" / "log.jsonl", ReplaySettings(filter="grid"))
    assert [u.best_pose for u in grid.updates] != [u.best_pose for u in live.updates]


def test_the_command_line_refuses_particle_counts_for_the_grid(tmp_path, capsys):
    assert main(["run", "--particles", "100", "--steps", "3", "--out", str(tmp_path / "r")]) == 2
    assert "--particles and --min-particles are for --filter mcl" in capsys.readouterr().err
    assert main(["run", "--filter", "mcl", "--particles", "10", "--min-particles", "20", "--steps", "3",
                 "--out", str(tmp_path / "r")]) == 2
    assert "min_particles=20 is above max_particles=10" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_bad_settings_are_refused():
    with pytest.raises(LocalizationError, match="min_particles=20 is above max_particles=10"):
        MclConfig(20, 10)
    with pytest.raises(LocalizationError, match="kld_epsilon=0"):
        MclConfig(kld_epsilon=0)
    with pytest.raises(LocalizationError, match="lost_samples=0; expected a positive integer"):
        MclConfig(lost_samples=0)
    with pytest.raises(LocalizationError, match="lost_prior < 1"):
        MclConfig(lost_prior=1.0)
    # a log from before the lost hypothesis names augmented MCL's rates: read, and unused
    old = {**MclConfig(300, 3000).to_dict(), "alpha_slow": 0.001, "alpha_fast": 0.1}
    assert MclConfig.from_dict(old) == MclConfig(300, 3000)
    with pytest.raises(LocalizationError, match="unknown field 'alpha'"):
        MclConfig.from_dict({"alpha": 0.1})
    with pytest.raises(LocalizationError, match="expected a numpy.random.Generator"):
        ParticleFilter(TUTORIAL, rng=3)
    pf = ParticleFilter(TUTORIAL, rng=np.random.default_rng(0), config=MclConfig(10, 10))
    with pytest.raises(LocalizationError, match=r"sonar reading of shape \(3,\); expected \(8,\)"):
        pf.correct(np.ones(3))
    with pytest.raises(LocalizationError, match="outside the map's bounds"):
        pf.set_pose(Pose(9.0, 1.0, 0.0))


# -- pictures --------------------------------------------------------------------------------------

def test_the_particle_frame_has_the_grid_frames_size_and_draws_the_particles(rng):
    grid = PoseGrid(TUTORIAL, 10)
    grid_frame = render_frame(grid, np.full(grid.shape, 1.0 / grid.size), np.ones(grid.shape))
    pf = ParticleFilter(TUTORIAL, rng=rng, config=MclConfig(50, 50))
    pf.set_particles(np.r_[1.0, 4.0], np.r_[1.0, 4.0], np.r_[0.0, 0.0], np.r_[1.0, 1e-5])
    frame = render_particle_frame(pf, update=3, step=15, true_pose=Pose(2.0, 1.0, 0.0))
    assert frame.shape == grid_frame.shape and frame.dtype == np.uint8
    from beliefbot.localization.render import panel_view
    view = panel_view(TUTORIAL, 400)
    heavy, light = view.to_px(np.array([[1.0, 1.0], [4.0, 4.0]])) + [0, 30]  # the title line
    # the heavy particle is under the estimate's robot; the light one is a purple dot
    assert tuple(frame[light[1], light[0]]) == (190, 110, 160)
    # Pr(o|s) leaves out a particle inside the wall at x = 2.5..2.6 and draws the one in the room
    pf.set_particles(np.r_[1.0, 2.55], np.r_[1.0, 1.0], np.r_[0.0, 0.0])
    pf.correct(np.full(8, 5.0))
    right = render_particle_frame(pf)[30:, 400 + 10:]
    room, wall = view.to_px(np.array([[1.0, 1.0], [2.55, 1.0]]))
    levels = {(40, 40, 220), (60, 180, 60), (230, 130, 40), (190, 110, 160)}

    def colors_near(px):
        return {tuple(c) for c in right[px[1] - 1:px[1] + 2, px[0] - 1:px[0] + 2].reshape(-1, 3)}
    assert not colors_near(wall) & levels
    # the particle in the room is the best: the orange robot stands on it
    assert (0, 140, 255) in colors_near(room)


def test_a_building_particle_frame_zooms_in_on_the_estimate_as_the_grid_frame_does(rng):
    office = load_map("office")
    grid = PoseGrid(office, 32, 52, 8)
    grid_frame = render_frame(grid, np.full(grid.shape, 1.0 / grid.size), np.ones(grid.shape))
    pf = ParticleFilter(office, rng=rng, config=MclConfig(50, 50))
    # a cloud of heavy particles 5 cm around (4, 5) and one light particle 1.5 m east of it
    x = np.r_[4.0 + rng.normal(0, 0.05, 30), 5.5]
    y = np.r_[5.0 + rng.normal(0, 0.05, 30), 5.0]
    pf.set_particles(x, y, np.zeros(31), np.r_[np.ones(30), 1e-5])
    frame = render_particle_frame(pf)
    assert frame.shape == grid_frame.shape
    w = panel_view(office, 400).size[0]
    top = 30  # one title line
    zoom = frame[top:top + 400, 2 * w + 20:]
    est = pf.estimate().pose
    view = zoom_view(office, est)
    heavy, light = view.to_px(np.array([[4.0, 5.0], [5.5, 5.0]]))
    # the estimate is the window's centre; the light particle is a purple dot 1.5 m to its right
    assert tuple(heavy) == pytest.approx((200, 200), abs=3)
    assert tuple(zoom[light[1], light[0]]) == (190, 110, 160)
    assert light[0] - heavy[0] == pytest.approx(1.5 * 380 / 6, abs=2)


def test_runs_render_either_filter(tmp_path):
    config = RunConfig(robot="sim:tutorial", steps=10, seed=1, filter="mcl", mcl=MclConfig(100, 500),
                       video=True, progress=False, kidnap_at=None)
    result = run(config, tmp_path / "run")
    import av

    with av.open(str(tmp_path / "run" / "belief.mp4")) as video:  # the particle frames, in H.264
        assert video.streams.video[0].codec_context.name == "h264"
        assert sum(1 for _ in video.decode(video=0)) == len(result.updates)
    assert (tmp_path / "run" / "belief.png").exists()
    assert (tmp_path / "run" / "report.html").exists()


def test_fresh_scouts_are_drawn_from_the_readings_likelihood():
    # the reading of a robot at a known pose: scouts picked from 50 candidates each fit it far
    # better than uniform poses do; with one candidate a scout is the uniform draw itself
    truth = Pose(1.2, 1.4, 0.7)
    reading = ranges_at_poses(TUTORIAL, np.array([truth.to_list()]))[0]
    factors, _ = reading_factors(BeamSensor().log_lut(PIONEER_3DX.n_sonars, PIONEER_3DX.max_range),
                                 quantize_ranges(reading, PIONEER_3DX.max_range))
    picked = ParticleFilter(TUTORIAL, rng=np.random.default_rng(1), sensor=BeamSensor())
    assert picked.config.scout_candidates == 50
    uniform = ParticleFilter(TUTORIAL, rng=np.random.default_rng(1), sensor=BeamSensor(),
                             config=MclConfig(scout_candidates=1))
    uniform.rng = np.random.default_rng(7)
    drawn = uniform._fresh_scouts(200, factors)
    for a, b in zip(drawn, uniform.free_space.sample(200, np.random.default_rng(7))):
        assert np.array_equal(a, b)
    fit = picked._weigh_poses(*picked._fresh_scouts(200, factors), factors)[1]
    anywhere = picked._weigh_poses(*drawn, factors)[1]
    assert np.median(fit) > 1e3 * max(np.median(anywhere), 1e-300)
    assert fit.mean() > 20 * anywhere.mean()
    with pytest.raises(LocalizationError, match="scout_candidates=0; expected a positive integer"):
        MclConfig(scout_candidates=0)
