"""The adaptive sonar model: its EM against known mixtures, its gate and prior, its file form,
and the filters learning with it."""

import json
import math

import numpy as np
import pytest

from beliefbot.localization import SensorModelError
from beliefbot.localization.adaptive import AdaptiveSensor
from beliefbot.localization.sensor import (COMPONENTS, RANGE_BINS, BeamSensor, RangeBeamSensor, beam_components,
                                           range_step, sensor_model_from_dict, sensor_model_from_spec)

MAX = 5.0
EDGES = (0.0, 2.5)


def draw_readings(model: BeamSensor, expected: np.ndarray, rng) -> np.ndarray:
    """Readings drawn from the beam mixture by its definition (the components' densities, not
    the table): expected (m,) bins, readings (m,) bins."""
    step = range_step(MAX)
    nominal = expected * step
    which = rng.choice(4, size=len(expected), p=[model.z_hit, model.z_short, model.z_max, model.z_rand])
    out = np.empty(len(expected))
    for n, (kind, z) in enumerate(zip(which, nominal)):
        if kind == 0:  # hit: the truncated Gaussian, by rejection
            while True:
                r = rng.normal(z + model.bias_m, model.sigma_hit_m)
                if 0 <= r <= MAX:
                    break
        elif kind == 1:  # short: the exponential truncated to [0, nominal], by inversion
            u = rng.random()
            r = -math.log(1 - u * (1 - math.exp(-model.lambda_short_per_m * z))) / model.lambda_short_per_m
        elif kind == 2:
            r = MAX
        else:
            r = rng.uniform(0, MAX)
        out[n] = r
    return np.rint(np.clip(out, 0, MAX) / step).astype(np.uint8)


def test_the_components_add_up_to_the_beam_table_exactly():
    beam = BeamSensor(z_hit=0.6, z_short=0.2, z_max=0.15, z_rand=0.05, sigma_hit_m=0.08, bias_m=-0.04,
                      lambda_short_per_m=0.7)
    parts = beam_components(beam, MAX)
    assert parts.shape == (len(COMPONENTS), RANGE_BINS, RANGE_BINS)
    with np.errstate(divide="ignore"):
        assert np.array_equal(np.maximum(np.log(parts.sum(axis=0)), beam.log_lut(1, MAX)[0]), beam.log_lut(1, MAX)[0])
    # each component's row is its weight's worth of probability over the observed bins
    for j, z in enumerate([beam.z_rand, beam.z_hit, beam.z_short, beam.z_max]):
        assert np.allclose(parts[j, 10:250].sum(axis=1), z, atol=1e-9)


def test_em_recovers_the_mixture_the_readings_were_drawn_from_in_each_band(rng):
    near = BeamSensor(z_hit=0.8, z_short=0.1, z_max=0.05, z_rand=0.05, sigma_hit_m=0.06, bias_m=-0.05,
                      lambda_short_per_m=1.5)
    far = BeamSensor(z_hit=0.5, z_short=0.05, z_max=0.3, z_rand=0.15, sigma_hit_m=0.15, bias_m=-0.10,
                     lambda_short_per_m=0.5)
    start = RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,))
    spec = AdaptiveSensor(start, prior_readings=10.0, refit_every=10)
    learner = spec.learner(2, MAX)
    step = range_step(MAX)
    # the truth: each update, a single cell (all the belief) whose two sonars see a near and a far wall
    for _ in range(3000):
        e = np.array([rng.integers(round(0.5 / step), round(2.4 / step)),
                      rng.integers(round(2.6 / step), round(4.5 / step))])
        o = np.array([draw_readings(near, e[:1], rng)[0], draw_readings(far, e[1:], rng)[0]], dtype=np.uint8)
        learner.observe(e[None, :].astype(np.uint8), np.ones(1), o, corrected=False)
    fitted = learner.mixture.sonars[0]
    for got, want in ((fitted[0], near), (fitted[1], far)):
        for name in ("z_hit", "z_short", "z_max", "z_rand"):
            assert getattr(got, name) == pytest.approx(getattr(want, name), abs=0.03), name
        assert got.bias_m == pytest.approx(want.bias_m, abs=0.01)
        assert got.sigma_hit_m == pytest.approx(want.sigma_hit_m, rel=0.15)
    # the no-wall band saw nothing: it keeps the starting mixture
    assert fitted[2] == start.sonars[0][2]


def test_nothing_is_learnt_from_a_spread_belief_and_the_prior_holds_an_unseen_band(rng):
    start = RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,))
    learner = AdaptiveSensor(start, min_mass=0.5, refit_every=1).learner(1, MAX)
    e, o = np.full((4, 1), 100, np.uint8), np.array([60], np.uint8)
    assert learner.observe(e, np.full(4, 0.1), o, corrected=False) is None  # 0.4 of the belief: below the gate
    assert learner.learnt == 0 and learner.mixture is start
    table = learner.observe(e, np.full(4, 0.2), o, corrected=False)  # 0.8: learnt, and refit at once
    assert learner.learnt == 1 and table is not None and table.shape == (1, RANGE_BINS, RANGE_BINS)
    # one reading against 100 of the prior's: the band moves a hundredth of the way
    near = learner.mixture.sonars[0][0]
    assert near.z_short > BeamSensor().z_short and near.z_short - BeamSensor().z_short < 0.01
    # the bands it did not see are the start's exactly
    assert learner.mixture.sonars[0][1:] == start.sonars[0][1:]
    # and the table it returns is the new mixture's
    assert np.array_equal(table[0], learner.mixture.log_lut(1, MAX)[0])


def _readings(model: BeamSensor, n: int, rng) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """n updates of 6 cells x 2 sonars: (expected bins (6, 2), prior weights (6,), reading (2,)),
    the reading drawn from ``model`` at the first cell (the truth)."""
    step = range_step(MAX)
    out = []
    for _ in range(n):
        truth = rng.integers(round(0.5 / step), round(4.0 / step), size=2)
        cells = np.vstack([truth, truth + rng.integers(-4, 5, size=(5, 2))]).astype(np.uint8)
        out.append((cells, rng.dirichlet(np.ones(6)), draw_readings(model, truth, rng)))
    return out


def test_the_learner_weighs_its_starts_by_the_evidence_of_the_readings(rng):
    biased = RangeBeamSensor(EDGES, ((BeamSensor(sigma_hit_m=0.05, bias_m=-0.10),) * 3,))
    unbiased = biased.without_bias()
    assert all(b.bias_m == 0 and b.sigma_hit_m == 0.05 for b in unbiased.sonars[0])
    spec = AdaptiveSensor(biased, refit_every=10**6, alternatives=(unbiased,))  # never refit: the starts stay
    tables = [m.log_lut(2, MAX) for m in spec.starts]
    for truth, want in ((unbiased.sonars[0][0], 1), (biased.sonars[0][0], 0)):
        updates = _readings(truth, 60, rng)
        before, after = spec.learner(2, MAX), spec.learner(2, MAX)
        by_hand, chosen = np.zeros(2), 0
        for cells, prior, o in updates:
            # by hand: log sum_m prior_m prod_i p_h(o_i | m), from each start's own table
            lik = np.array([np.exp(t[0, cells[:, 0], o[0]] + t[1, cells[:, 1], o[1]]) for t in tables])
            by_hand += np.log(lik @ prior)
            before.observe(cells, prior, o, corrected=False)
            # the grid's way: the posterior under the start in use, which the learner undoes
            posterior = prior * lik[after.chosen]
            after.observe(cells, posterior / posterior.sum(), o, corrected=True)
            if by_hand[1 - chosen] - by_hand[chosen] > math.log(100):  # a Bayes factor of 100
                chosen = 1 - chosen
            assert before.chosen == after.chosen == chosen
            assert np.allclose(before.log_evidence, by_hand - by_hand[chosen], atol=1e-9)
            assert np.allclose(after.log_evidence, before.log_evidence, atol=1e-9)
        assert before.chosen == want and before.log_evidence[1 - want] < -10
        assert before.mixture is spec.starts[want]


def test_a_change_of_start_hands_the_filter_that_start_s_table(rng):
    biased = RangeBeamSensor(EDGES, ((BeamSensor(sigma_hit_m=0.05, bias_m=-0.10),) * 3,))
    spec = AdaptiveSensor(biased, refit_every=10**6, alternatives=(biased.without_bias(),))
    learner = spec.learner(2, MAX)
    tables = []
    for cells, prior, o in _readings(biased.without_bias().sonars[0][0], 30, rng):
        was = learner.chosen
        table = learner.observe(cells, prior, o, corrected=False)
        assert (table is None) == (learner.chosen == was)
        if table is not None:
            tables.append(table)
    assert learner.chosen == 1 and tables
    assert np.array_equal(tables[-1][0], spec.alternatives[0].log_lut(2, MAX)[0])


def test_the_adaptive_model_reads_and_writes_json_and_names_a_bad_field():
    spec = sensor_model_from_spec("adaptive")
    assert isinstance(spec, AdaptiveSensor) and spec.base == sensor_model_from_spec("calibrated")
    again = sensor_model_from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec
    # a beam as the start is the same mixture in every band
    beam = AdaptiveSensor(BeamSensor())
    assert isinstance(beam.base, RangeBeamSensor) and set(beam.base.sonars[0]) == {BeamSensor()}
    with pytest.raises(SensorModelError, match="field 'prior_readings' is -1"):
        sensor_model_from_dict({"model": "adaptive", "base": {"model": "beam"}, "prior_readings": -1})
    with pytest.raises(SensorModelError, match="a 'gauss' model; expected a beam mixture"):
        sensor_model_from_dict({"model": "adaptive", "base": {"model": "gauss"}})
    with pytest.raises(SensorModelError, match="refit_every"):
        AdaptiveSensor(BeamSensor(), refit_every=0)
    # the default weighs the calibrated start against the same mixture without its biases
    assert spec.alternatives == (spec.base.without_bias(),)
    with pytest.raises(SensorModelError, match=r"field 'alternatives\[0\]': a 'gauss' model"):
        sensor_model_from_dict({"model": "adaptive", "base": {"model": "beam"}, "alternatives": [{"model": "gauss"}]})
    with pytest.raises(SensorModelError, match="field 'alternatives' is 3; expected a list"):
        sensor_model_from_dict({"model": "adaptive", "base": {"model": "beam"}, "alternatives": 3})
    with pytest.raises(SensorModelError, match=r"'alternatives\[0\]' has 1 rows of bands from \[0.0, 2.5\] m"):
        AdaptiveSensor(BeamSensor(), alternatives=(RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,)),))
    # a ring it was not fitted on is served by mounting, as the calibrated model is
    ring16 = [math.radians(a) for a in range(0, 360, 360 // 16)][:16]
    assert len(spec.for_ring(ring16).base.sonars) == 16 and len(spec.for_ring(ring16).alternatives[0].sonars) == 16


def follow(filt, steps) -> None:
    """Fold ``steps`` of a log into ``filt``: each one's odometry since the last, then its reading."""
    odom = None
    for step in steps:
        if odom is not None:
            filt.predict(step.odometry.relative_to(odom))
        filt.correct(step.sonar)
        odom = step.odometry


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    """A simulated run on the realistic ring (the default), 150 steps, no video."""
    from beliefbot.behaviors.runs import RunConfig, run
    out = tmp_path_factory.mktemp("adaptive") / "r"
    run(RunConfig(robot="sim:tutorial", steps=150, seed=4, video=False, kidnap_at=None), out)
    return out / "log.jsonl"


def test_the_grid_filter_learns_the_same_on_both_backends_and_replays_learn_alike(sim_log):
    from beliefbot.behaviors.runs import ReplaySettings, replay
    from beliefbot.localization import GridFilter, PoseGrid
    from beliefbot.maps import load_map
    from beliefbot.robot import read_log

    log = read_log(sim_log)
    spec = AdaptiveSensor(RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,)), refit_every=2)
    grid = PoseGrid(load_map("tutorial"), 20, 20, 20, geometry=log.header.geometry)
    fast, ref = (GridFilter.for_grid(grid, sensor=spec, backend=b, cache=False) for b in ("numba", "numpy"))
    odom = None
    for step in log.steps[::5]:
        for f in (fast, ref):
            if odom is not None:
                f.predict(step.odometry.relative_to(odom))
            f.correct(step.sonar)
        odom = step.odometry
        assert np.allclose(fast.belief, ref.belief, atol=1e-9)
    assert fast.learner.learnt == ref.learner.learnt > 2
    assert fast.learner.mixture != spec.base
    for a, b in zip(fast.learner.mixture.sonars[0], ref.learner.mixture.sonars[0]):
        assert a.bias_m == pytest.approx(b.bias_m, abs=1e-9) and a.z_hit == pytest.approx(b.z_hit, abs=1e-9)
    # a replay learns what another replay of the log learns: the state is the filter's, the spec frozen
    first = [u.estimate.pose for u in replay(sim_log, ReplaySettings(sensor=spec)).updates]
    second = [u.estimate.pose for u in replay(sim_log, ReplaySettings(sensor=spec)).updates]
    assert first == second


def test_learning_explains_a_simulated_run_better_than_the_mixture_it_started_from(sim_log):
    from beliefbot.behaviors.runs import ReplaySettings, replay
    start = RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,))
    fixed = replay(sim_log, ReplaySettings(sensor=start)).summary
    learnt = replay(sim_log, ReplaySettings(sensor=AdaptiveSensor(start))).summary
    assert learnt.mean_log_evidence > fixed.mean_log_evidence


def test_our_simulator_s_readings_choose_the_default_s_calibrated_start(sim_log):
    # the default weighs the calibrated mixture, fitted on this simulator's realistic ring, against
    # the same without its biases: the readings of a run on that ring choose the calibrated one
    from beliefbot.behaviors.runs import default_sensor
    from beliefbot.localization import GridFilter, PoseGrid
    from beliefbot.maps import load_map
    from beliefbot.robot import read_log

    log = read_log(sim_log)
    grid = PoseGrid(load_map("tutorial"), 20, 20, 20, geometry=log.header.geometry)
    f = GridFilter.for_grid(grid, sensor=default_sensor(log.header.geometry), cache=False)
    follow(f, log.steps[::5])
    assert f.learner.learnt >= 20 and f.learner.chosen == 0
    assert f.learner.log_evidence[1] < -10


def test_the_particle_filter_learns_from_the_particles_near_its_estimate(sim_log, rng):
    from beliefbot.localization.mcl import MclConfig, ParticleFilter
    from beliefbot.maps import load_map
    from beliefbot.robot import read_log

    log = read_log(sim_log)
    spec = AdaptiveSensor(RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,)), refit_every=2)
    pf = ParticleFilter(load_map("tutorial"), log.header.geometry, rng=rng, sensor=spec, config=MclConfig())
    before = pf._log_lut
    follow(pf, log.steps[::5])
    assert pf.learner.learnt > 2 and pf._log_lut is not before
    assert np.allclose(pf._log_lut[0], pf.learner.mixture.log_lut(1, log.header.geometry.max_range)[0], atol=1e-9)


def test_the_particle_filter_teaches_its_predicted_weights_near_its_corrected_estimate(sim_log):
    # by hand: a fresh learner fed the particles near the corrected estimate with the weights
    # they had before the reading learns what the filter's learner learnt; the corrected
    # weights (what the grid filter teaches) would teach it something else
    from beliefbot.localization.mcl import NEIGHBOURHOOD_M, NEIGHBOURHOOD_RAD, MclConfig, ParticleFilter, near_pose
    from beliefbot.localization.sensor import quantize_ranges, reading_factors
    from beliefbot.maps import load_map
    from beliefbot.robot import read_log

    log = read_log(sim_log)
    geometry, step = log.header.geometry, log.steps[40]
    spec = AdaptiveSensor(RangeBeamSensor(EDGES, ((BeamSensor(),) * 3,)), refit_every=1)
    pf = ParticleFilter(load_map("tutorial"), geometry, rng=np.random.default_rng(3), sensor=spec,
                        config=MclConfig(resample_ess=1e-9))  # never resampled: the particles stay put
    rng = np.random.default_rng(4)
    truth = step.true_pose
    n = 3000
    pf.set_particles(truth.x + rng.normal(0, 0.08, n), truth.y + rng.normal(0, 0.08, n),
                     truth.theta + rng.normal(0, 0.1, n), rng.uniform(0.5, 1.5, n))
    predicted = pf.weights.copy()
    observed = quantize_ranges(np.asarray(step.sonar), geometry.max_range)
    bins, _ = pf.cast_and_weigh(reading_factors(pf._log_lut, observed)[0])
    pf.correct(step.sonar)
    assert pf.learner.learnt == 1
    near = near_pose(pf.x, pf.y, pf.theta, pf.estimate().pose, NEIGHBOURHOOD_M, NEIGHBOURHOOD_RAD)
    by_hand = spec.learner(geometry.n_sonars, geometry.max_range)
    by_hand.observe(bins[near], predicted[near], observed, corrected=False)
    assert pf.learner.mixture == by_hand.mixture != spec.base
    corrected = spec.learner(geometry.n_sonars, geometry.max_range)
    corrected.observe(bins[near], pf.weights[near], observed, corrected=True)
    assert corrected.mixture != by_hand.mixture
