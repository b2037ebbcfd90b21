import math

import numpy as np
import pytest

from beliefbot.localization import LocalizationError
from beliefbot.localization.calibration import (fit_beam, fit_gaussian, fit_range_beam, residual_histogram,
                                                residual_stats)
from beliefbot.localization.ranges import ranges_at_poses
from beliefbot.localization.sensor import BeamSensor, RangeBeamSensor
from beliefbot.maps import PIONEER_3DX, load_map

MAX = 5.0


def gaussian_data(rng, n=4000):
    expected = rng.uniform(0.3, 4.0, (n, 8))
    bias = np.linspace(-0.05, 0.05, 8)
    sigma = np.linspace(0.02, 0.09, 8)
    observed = np.clip(expected + bias + rng.normal(0, 1, (n, 8)) * sigma, 0, MAX)
    return expected, observed, bias, sigma


def test_gaussian_fit_recovers_known_bias_and_sigma_per_sonar(rng):
    expected, observed, bias, sigma = gaussian_data(rng)
    model = fit_gaussian(expected, observed, MAX)
    np.testing.assert_allclose(model.bias_m, bias, atol=0.005)
    np.testing.assert_allclose(model.sigma_m, sigma, rtol=0.05)
    stats = residual_stats(expected, observed, MAX)
    assert [s.n for s in stats] == [4000] * 8
    np.testing.assert_allclose([s.robust_sigma_m for s in stats], sigma, rtol=0.08)


def test_robust_fit_ignores_a_few_wild_readings(rng):
    expected, observed, bias, sigma = gaussian_data(rng)
    wild = rng.random(observed.shape) < 0.05
    observed = np.where(wild, rng.uniform(0, 4.9, observed.shape), observed)
    plain = fit_gaussian(expected, observed, MAX)
    robust = fit_gaussian(expected, observed, MAX, robust=True)
    assert min(plain.sigma_m) > 0.2                          # the outliers inflate the plain fit
    np.testing.assert_allclose(robust.sigma_m, sigma, rtol=0.2)


def sample_beam(rng, truth: BeamSensor, expected: np.ndarray) -> np.ndarray:
    """Draw readings from the beam mixture by its generative story (independent of the EM code)."""
    n = expected.size
    zs = expected.ravel()
    which = rng.choice(4, size=n, p=[truth.z_hit, truth.z_short, truth.z_max, truth.z_rand])
    hit = zs + truth.bias_m + rng.normal(0, truth.sigma_hit_m, n)
    while True:  # truncate the hit Gaussian to [0, max] by redrawing
        bad = (hit < 0) | (hit > MAX)
        if not bad.any():
            break
        hit[bad] = zs[bad] + truth.bias_m + rng.normal(0, truth.sigma_hit_m, bad.sum())
    # exponential truncated to [0, zs] by inverse CDF
    u = rng.random(n)
    short = -np.log(1 - u * (1 - np.exp(-truth.lambda_short_per_m * zs))) / truth.lambda_short_per_m
    z = np.select([which == 0, which == 1, which == 2], [hit, short, np.full(n, MAX)], rng.uniform(0, MAX, n))
    return z.reshape(expected.shape)


def test_beam_em_recovers_the_mixture_it_was_drawn_from(rng):
    truth = BeamSensor(z_hit=0.7, z_short=0.12, z_max=0.1, z_rand=0.08, sigma_hit_m=0.06,
                       lambda_short_per_m=1.5, bias_m=0.02)
    expected = rng.uniform(0.5, 4.0, (3000, 8))
    fit = fit_beam(expected, sample_beam(rng, truth, expected), MAX, min_weight=0.0)
    m = fit.model
    assert m.z_hit == pytest.approx(0.7, abs=0.02)
    assert m.z_short == pytest.approx(0.12, abs=0.02)
    assert m.z_max == pytest.approx(0.10, abs=0.01)
    assert m.z_rand == pytest.approx(0.08, abs=0.02)
    assert m.sigma_hit_m == pytest.approx(0.06, rel=0.1)
    assert m.bias_m == pytest.approx(0.02, abs=0.005)
    assert m.lambda_short_per_m == pytest.approx(1.5, rel=0.25)
    assert math.isfinite(fit.log_likelihood) and fit.iterations > 1


def test_histogram_image_and_bad_input(rng):
    expected, observed, _, _ = gaussian_data(rng, 200)
    img = residual_histogram(expected, observed, MAX, size=(400, 200))
    assert img.shape == (200, 400, 3) and img.dtype == np.uint8
    assert (img[100:160, 150:250, 0] > 150).any() and (img[:, :, 2] > 150).any()
    with pytest.raises(LocalizationError, match="must both be"):
        fit_gaussian(expected, observed[:, :7], MAX)
    with pytest.raises(LocalizationError, match="no readings"):
        fit_beam(np.zeros((0, 8)), np.zeros((0, 8)), MAX)


def test_beam_weights_keep_a_floor(rng):
    expected, observed, _, _ = gaussian_data(rng, 500)  # pure Gaussian: no short, max or rand readings
    m = fit_beam(expected, observed, MAX, min_weight=0.01).model
    assert min(m.z_short, m.z_max, m.z_rand) >= 0.0099 and m.z_hit > 0.95
    assert m.z_hit + m.z_short + m.z_max + m.z_rand == pytest.approx(1.0)


def test_a_sonar_without_echoes_takes_the_pooled_fit(rng):
    expected, observed, bias, sigma = gaussian_data(rng, 500)
    expected[:, 0] = observed[:, 0] = MAX  # sonar 0 faces open space: never a wall, never an echo
    model = fit_gaussian(expected, observed, MAX)
    pooled = (observed[:, 1:] - expected[:, 1:]).ravel()
    assert model.sigma_m[0] == pytest.approx(pooled.std(ddof=1))
    np.testing.assert_allclose(model.sigma_m[1:], sigma[1:], rtol=0.1)


def test_a_known_range_dependent_model_is_recovered_band_by_band(rng):
    # a robot at random free poses of the tutorial room, its readings drawn from a model whose
    # hit noise, bias and no-echo chance grow with range and differ between sonars
    world = load_map("tutorial")
    poses = np.array([world.random_free_pose(rng, PIONEER_3DX.radius).to_list() for _ in range(6000)])
    expected = ranges_at_poses(world, poses, PIONEER_3DX)
    edges = (0.0, 1.0, 2.5)

    def truth(i, j):
        return BeamSensor(z_hit=0.85 - 0.1 * j, z_short=0.05, z_max=0.05 + 0.1 * j, z_rand=0.05,
                          sigma_hit_m=0.02 + 0.04 * j + 0.005 * i, lambda_short_per_m=1.0, bias_m=-0.03 * j)

    known = RangeBeamSensor(edges, tuple(tuple(truth(i, j) for j in range(4)) for i in range(8)))
    band = known.band_of(expected, MAX)
    observed = np.empty_like(expected)
    for i in range(8):
        for j in range(4):
            rows = band[:, i] == j
            observed[rows, i] = sample_beam(rng, truth(i, j), expected[rows, i:i + 1])[:, 0]
    fit = fit_range_beam(expected, observed, MAX, band_edges_m=edges, min_readings=800)
    assert fit.counts.sum() == expected.size
    own = ~fit.pooled[:, :3]
    assert own.sum() >= 12  # most sonars have enough readings of their own in the wall bands
    for i, j in zip(*np.nonzero(own)):
        m, t = fit.model.sonars[i][j], truth(i, j)
        assert m.sigma_hit_m == pytest.approx(t.sigma_hit_m, rel=0.2), (i, j)
        assert m.bias_m == pytest.approx(t.bias_m, abs=0.01), (i, j)
        assert m.z_hit == pytest.approx(t.z_hit, abs=0.05), (i, j)
        assert m.z_max == pytest.approx(t.z_max, abs=0.04), (i, j)
    # the fitted model explains held-out readings better than one mixture for all
    test_poses = np.array([world.random_free_pose(rng, PIONEER_3DX.radius).to_list() for _ in range(1000)])
    e2 = ranges_at_poses(world, test_poses, PIONEER_3DX)
    o2 = np.empty_like(e2)
    b2 = known.band_of(e2, MAX)
    for i in range(8):
        for j in range(4):
            rows = b2[:, i] == j
            o2[rows, i] = sample_beam(rng, truth(i, j), e2[rows, i:i + 1])[:, 0]
    one = fit_beam(expected, observed, MAX).model

    def loglik(model):
        lut = model.log_lut(8, MAX)
        q = lambda r: np.rint(np.clip(r, 0, MAX) / (MAX / 255)).astype(int)
        return lut[np.arange(8)[None, :], q(e2), q(o2)].sum()
    assert loglik(fit.model) > loglik(one) + 100


def test_a_sixteen_sonar_ring_is_fitted_per_sonar_and_served_to_a_p3dx(rng):
    # a p3dx's 16 sonars at random free poses of the tutorial room, readings drawn from one
    # mixture whose hit bias is the sonar's own: -2 cm in front (0-7), +4 cm at the back (8-15)
    from beliefbot.maps import robot_type
    p3dx = robot_type("p3dx").geometry
    world = load_map("tutorial")
    poses = np.array([world.random_free_pose(rng, p3dx.radius).to_list() for _ in range(3000)])
    expected = ranges_at_poses(world, poses, p3dx)
    assert expected.shape == (3000, 16)

    def truth(i):
        return BeamSensor(z_hit=0.8, z_short=0.05, z_max=0.1, z_rand=0.05, sigma_hit_m=0.03,
                          bias_m=-0.02 if i < 8 else 0.04)

    observed = np.column_stack([sample_beam(rng, truth(i), expected[:, i:i + 1])[:, 0] for i in range(16)])
    bearings = tuple(s.theta for s in p3dx.sonars)
    fit = fit_range_beam(expected, observed, MAX, band_edges_m=(0.0, 2.0), min_readings=300, bearings_rad=bearings)
    model = fit.model
    assert len(model.sonars) == 16 and model.bearings_rad == bearings
    # every sonar's wall band has readings enough of its own, and its bias is that sonar's
    for i in range(16):
        assert not fit.pooled[i, 0]
        assert model.sonars[i][0].bias_m == pytest.approx(truth(i).bias_m, abs=0.01), i
    # it serves the ring it was fitted on as it is, and its table is per sonar
    assert model.for_ring(bearings) is model
    lut = model.log_lut(16, MAX)
    assert lut.shape == (16, 256, 256) and not np.allclose(lut[0], lut[8])
    # and serves the lab's front ring of 8 by mounting: each front sonar is its own row
    front = model.for_ring([s.theta for s in PIONEER_3DX.sonars])
    assert [r[0].bias_m for r in front.sonars] == [model.sonars[i][0].bias_m for i in range(8)]
