import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import (BeamSensor, GaussianSensor, SensorModel, SensorModelError, load_sensor_model,
                                    save_sensor_model)
from beliefbot.localization.sensor import (LAB_SENSOR, LOG_FLOOR, RANGE_BINS, RangeBeamSensor, quantize_ranges,
                                           range_step, reading_factors, sensor_model_from_dict,
                                           sensor_model_from_spec)
from beliefbot.maps import BeliefbotError

MAX = 5.0
STEP = MAX / 255


def banded(n_sonars=8):
    """A RangeBeamSensor whose noise grows with range and differs by sonar."""
    edges = (0.0, 1.0, 2.5)
    return RangeBeamSensor(edges, tuple(
        tuple(BeamSensor(0.8 - 0.1 * j, 0.05, 0.1 + 0.05 * j, 0.05 + 0.05 * j, 0.02 + 0.03 * j + 0.01 * i, 1.0, -0.01 * j)
              for j in range(len(edges) + 1)) for i in range(n_sonars)))


def normal_cdf(x, mu, sigma):
    """Pr(N(mu, sigma^2) < x) through erfc, accurate in the lower tail."""
    return 0.5 * math.erfc(-(x - mu) / (sigma * math.sqrt(2)))


def bin_edges(k):
    return max(0.0, (k - 0.5) * STEP), min(MAX, (k + 0.5) * STEP)


def test_quantisation_has_2_cm_bins_ending_at_the_maximum_range():
    assert range_step(MAX) == pytest.approx(0.0196, abs=1e-4)
    r = np.array([-1.0, 0.0, 0.5 * STEP - 1e-9, 0.5 * STEP + 1e-9, 1.0, MAX - 1e-6, MAX, 7.0])
    assert quantize_ranges(r, MAX).tolist() == [0, 0, 0, 1, round(1.0 / STEP), 255, 255, 255]
    assert quantize_ranges(r, MAX).dtype == np.uint8


@pytest.mark.parametrize("model", [GaussianSensor(0.5), GaussianSensor(0.03, -0.1), BeamSensor(),
                                   BeamSensor(0.5, 0.2, 0.2, 0.1, 0.05, 3.0), banded()])
def test_every_row_of_a_table_is_a_distribution_over_the_observed_bins(model):
    lut = model.log_lut(8, MAX)
    assert lut.shape == (8, RANGE_BINS, RANGE_BINS)
    assert np.isfinite(lut).all() and lut.min() >= LOG_FLOOR
    assert_allclose(np.exp(lut).sum(axis=2), 1.0, atol=1e-9)


def test_the_gaussian_table_is_the_clipped_normal_mass_of_each_bin():
    sigma, bias = 0.5, [0.0, 0.1, -0.2, 0, 0, 0, 0, 0.3]
    lut = GaussianSensor(sigma, bias).log_lut(8, MAX)
    for i, e, k in [(0, 100, 120), (1, 100, 100), (2, 3, 0), (7, 250, 255), (0, 255, 255), (2, 40, 200)]:
        mu = e * STEP + bias[i]
        lo, hi = bin_edges(k)
        lo = -math.inf if k == 0 else lo      # bin 0 takes readings below 0
        hi = math.inf if k == 255 else hi     # bin 255 takes readings beyond the range
        if lo > mu:  # reflect, so the upper tail does not cancel against 1
            lo, hi, mu = -hi, -lo, -mu
        mass = normal_cdf(hi, mu, sigma) - normal_cdf(lo, mu, sigma)
        assert lut[i, e, k] == pytest.approx(math.log(mass), rel=1e-9), (i, e, k)


def test_the_gaussian_table_is_accurate_far_in_the_tails():
    lut = GaussianSensor(0.1).log_lut(1, MAX)
    row = lut[0, 0, 150:186]  # 29 to 36 sigma away
    assert np.all(np.diff(row) < 0)
    # log of the integral of the standard normal density over each bin, [a, a + w] in sigmas:
    # -a^2/2 - log sqrt(2 pi) + log of the integral of exp(-a t - t^2/2) over [0, w], numerically
    a = (np.arange(150, 186) - 0.5) * STEP / 0.1
    w = STEP / 0.1
    t = np.linspace(0, w, 20001)
    integral = np.trapezoid(np.exp(-a[:, None] * t - t ** 2 / 2), t, axis=1)
    assert_allclose(row, -a ** 2 / 2 - 0.5 * np.log(2 * np.pi) + np.log(integral), rtol=1e-7)
    assert (lut[0, 0, 190:] == LOG_FLOOR).all()  # beyond 1e-300 it is floored, never -inf


def test_per_sonar_bias_moves_each_sonars_peak():
    lut = GaussianSensor(0.1, [0.0, 0.2, -0.4, 0, 0, 0, 0, 0]).log_lut(8, MAX)
    e = 100
    assert lut[0, e].argmax() == e
    assert lut[1, e].argmax() == e + round(0.2 / STEP)
    assert lut[2, e].argmax() == e - round(0.4 / STEP)


def test_beam_components_by_hand():
    e = 102  # nominal 2.0 m
    nominal = e * STEP
    rand = np.exp(BeamSensor(0, 0, 0, 1, 0.1, 1).log_lut(1, MAX)[0, e])
    assert_allclose(rand[1:255], STEP / MAX)
    assert_allclose(rand[[0, 255]], STEP / 2 / MAX)
    maxr = BeamSensor(0, 0, 1, 0, 0.1, 1).log_lut(1, MAX)[0, e]
    assert maxr[255] == pytest.approx(0.0) and (maxr[:255] == LOG_FLOOR).all()
    short = np.exp(BeamSensor(0, 1, 0, 0, 0.1, 2.0).log_lut(1, MAX)[0, e])
    for k in (0, 10, 101, 102):
        lo, hi = bin_edges(k)
        hi = min(hi, nominal)
        expected = (math.exp(-2 * lo) - math.exp(-2 * hi)) / (1 - math.exp(-2 * nominal))
        assert short[k] == pytest.approx(expected, rel=1e-9)
    assert (short[103:] < 1e-290).all()
    hit = np.exp(BeamSensor(1, 0, 0, 0, 0.3, 1).log_lut(1, MAX)[0, 250])  # truncated at 5 m
    mu = 250 * STEP
    inside = normal_cdf(MAX, mu, 0.3) - normal_cdf(0, mu, 0.3)
    for k in (200, 250, 255):
        lo, hi = bin_edges(k)
        assert hit[k] == pytest.approx((normal_cdf(hi, mu, 0.3) - normal_cdf(lo, mu, 0.3)) / inside, rel=1e-9)


@pytest.mark.parametrize("beam", [BeamSensor(0.8, 0.1, 0.05, 0.05, 0.06, 1.0, -0.1),  # near 0: truncated
                                  BeamSensor(0.9, 0.05, 0.05, 0.0, 0.01, 3.0, 0.02),    # no random share
                                  BeamSensor(0.5, 0.2, 0.1, 0.2, 0.4, 0.5, 0.3)])
def test_beam_table_is_the_exhaustive_one_bit_for_bit(beam):
    """The hit is evaluated only within reach of its mean and from shared edges: the table is
    the same bits as every bin's normal mass computed on its own, and the skipped shares are
    below 1e-20 of the smallest other share a bin gets (or 1e-300)."""
    from beliefbot.localization.sensor import _log_normal_mass, beam_components, components_log
    mass = _log_normal_mass.py_func
    parts = beam_components(beam, MAX)
    hit = np.zeros((RANGE_BINS, RANGE_BINS))
    for e in range(RANGE_BINS):
        mu = e * STEP + beam.bias_m
        total = math.exp(mass(-mu / beam.sigma_hit_m, (MAX - mu) / beam.sigma_hit_m))
        for k in range(RANGE_BINS):
            lo, hi = bin_edges(k)
            hit[e, k] = beam.z_hit * math.exp(mass((lo - mu) / beam.sigma_hit_m, (hi - mu) / beam.sigma_hit_m)) / total
    skipped = parts[1] == 0.0
    assert np.array_equal(parts[1][~skipped], hit[~skipped])
    assert skipped.any()
    assert (hit[skipped] < 1e-20 * max(beam.z_rand * STEP / 2 / MAX, 1e-300)).all()
    exhaustive = parts.copy()
    exhaustive[1] = hit
    table = np.empty((RANGE_BINS, RANGE_BINS))
    components_log(exhaustive, (0, RANGE_BINS), table)
    assert np.array_equal(beam.log_lut(1, MAX)[0], table)


def test_mixture_is_the_weighted_sum_of_its_components():
    parts = [BeamSensor(*w, 0.2, 1.5).log_lut(1, MAX)[0] for w in np.eye(4)]
    mix = BeamSensor(0.6, 0.2, 0.15, 0.05, 0.2, 1.5).log_lut(1, MAX)[0]
    expected = sum(w * np.where(p > LOG_FLOOR, np.exp(p), 0.0) for w, p in zip((0.6, 0.2, 0.15, 0.05), parts))
    assert_allclose(np.exp(mix), expected, rtol=1e-9)


def test_beam_weights_must_sum_to_one():
    with pytest.raises(SensorModelError, match=r"z_hit \+ z_short \+ z_max \+ z_rand = 1.1; expected them to sum to 1"):
        BeamSensor(0.8, 0.1, 0.1, 0.1)
    with pytest.raises(SensorModelError, match="field 'z_short': -0.1 must be >= 0"):
        BeamSensor(1.0, -0.1, 0.05, 0.05)


def test_reading_factors_rescale_each_column_to_a_peak_of_one(rng):
    lut = GaussianSensor(0.3, 0.05).log_lut(8, MAX)
    observed = rng.integers(0, 256, 8).astype(np.uint8)
    factors, log_peak = reading_factors(lut, observed)
    assert_allclose(factors.max(axis=1), 1.0)
    e = rng.integers(0, 256, 8)
    direct = sum(lut[i, e[i], observed[i]] for i in range(8))
    assert np.log(np.prod(factors[np.arange(8), e])) + log_peak == pytest.approx(direct)


@pytest.mark.parametrize("model", [GaussianSensor(0.4), GaussianSensor([0.1 * i + 0.1 for i in range(8)], 0.02),
                                   BeamSensor(0.7, 0.1, 0.1, 0.1, 0.12, 0.8, -0.03), banded()])
def test_model_files_round_trip(tmp_path, model):
    path = tmp_path / "sensor.json"
    save_sensor_model(path, model)
    assert json.loads(path.read_text())["model"] == model.model
    assert load_sensor_model(path) == model
    assert sensor_model_from_dict(model.to_dict()) == model
    assert SensorModel.from_dict(json.loads(json.dumps(model.to_dict()))) == model
    assert [p.name for p in tmp_path.iterdir()] == ["sensor.json"]


@pytest.mark.parametrize("text, message", [
    ("{not json", r"bad.json: not JSON \(line 1"),
    ("[1, 2]", 'bad.json: expected a JSON object with a "model" field'),
    ('{"sigma_m": 0.5}', "bad.json: missing field 'model'"),
    ('{"model": "laser"}', "bad.json: field 'model' is 'laser'; expected one of \\['adaptive', 'beam', 'gauss', 'range_beam'\\]"),
    ('{"model": "range_beam", "band_edges_m": [0, 2, 1], "sonars": [[{}, {}, {}, {}]]}',
     "bad.json: field 'band_edges_m': expected increasing ranges starting at 0"),
    ('{"model": "range_beam", "band_edges_m": [0, 2], "sonars": [[{}, {}]]}',
     "bad.json: field 'sonars': sonar 0: expected 3 bands"),
    ('{"model": "range_beam", "band_edges_m": [0], "sonars": [[{}, {"z_hit": 2}]]}',
     "bad.json: sonars\\[0\\]\\[1\\]: beam weights"),
    ('{"model": "gauss", "sigma": 0.5}', "bad.json: unknown field 'sigma' for model 'gauss'"),
    ('{"model": "gauss", "sigma_m": -0.5}', "bad.json: field 'sigma_m': -0.5 must be positive"),
    ('{"model": "gauss", "sigma_m": [0.5, "x"]}', "bad.json: field 'sigma_m': 'x' is not a finite number"),
    ('{"model": "gauss", "bias_m": []}', "bad.json: field 'bias_m': expected a number or a non-empty list"),
    ('{"model": "beam", "z_hit": 0.5}', "bad.json: beam weights .* expected them to sum to 1"),
    ('{"model": "beam", "sigma_hit_m": [0.1, 0.2]}', "bad.json: field 'sigma_hit_m': expected one number"),
])
def test_bad_model_files_give_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(SensorModelError, match=message) as info:
        load_sensor_model(path)
    assert "\n" not in str(info.value)


def test_missing_file_and_missing_folder(tmp_path):
    with pytest.raises(SensorModelError, match="cannot read sensor model"):
        load_sensor_model(tmp_path / "nope.json")
    with pytest.raises(BeliefbotError, match="does not exist"):
        save_sensor_model(tmp_path / "no" / "s.json", GaussianSensor())


def test_per_sonar_lists_must_match_the_robot():
    with pytest.raises(SensorModelError, match="field 'sigma_m' has 3 values; the robot has 8 sonars"):
        GaussianSensor([0.1, 0.2, 0.3]).log_lut(8, MAX)


def test_a_banded_model_uses_each_bands_mixture_for_the_nominal_ranges_in_it():
    model = banded()
    lut = model.log_lut(8, MAX)
    nominal = np.arange(RANGE_BINS) * STEP
    for i in (0, 7):
        for e in range(RANGE_BINS):
            # bands by hand: [0, 1), [1, 2.5), [2.5, max), and the maximum range itself
            j = 3 if e == RANGE_BINS - 1 else (0 if nominal[e] < 1.0 else 1 if nominal[e] < 2.5 else 2)
            assert_allclose(lut[i, e], model.sonars[i][j].log_lut(1, MAX)[0, e])
    assert not np.allclose(lut[0], lut[7])  # the sonars differ
    with pytest.raises(SensorModelError, match="field 'sonars' has 8 values; the robot has 16 sonars"):
        model.log_lut(16, MAX)


def test_models_by_name():
    assert sensor_model_from_spec("lab") is LAB_SENSOR and LAB_SENSOR == GaussianSensor(sigma_m=0.5)
    assert sensor_model_from_spec("gauss", sigma_m=0.2) == GaussianSensor(0.2)
    assert sensor_model_from_spec("beam") == BeamSensor()
    with pytest.raises(SensorModelError, match="--sigma goes with --sensor-model gauss"):
        sensor_model_from_spec("lab", sigma_m=0.2)


def test_a_model_learnt_on_eight_sonars_serves_sixteen_by_mounting():
    from beliefbot.maps import PIONEER_3DX, robot_type
    front = [s.theta for s in PIONEER_3DX.sonars]          # 90, 50, 30, 10, -10, -30, -50, -90 degrees
    p3dx = [s.theta for s in robot_type("p3dx").geometry.sonars]
    model = RangeBeamSensor(banded().band_edges_m, banded().sonars, tuple(front))
    served = model.for_ring(p3dx)
    # by hand: the front eight are the fitted ones; a rear sonar at b takes the front one at 180 - b
    # (-90 -> -90, -130 -> -50, -150 -> -30, -170 -> -10, 170 -> 10, 150 -> 30, 130 -> 50, 90 -> 90)
    rows = [0, 1, 2, 3, 4, 5, 6, 7, 7, 6, 5, 4, 3, 2, 1, 0]
    assert served.sonars == tuple(model.sonars[i] for i in rows)
    assert served.bearings_rad == tuple(p3dx)
    lut = served.log_lut(16, MAX)
    assert_allclose(lut[9], model.log_lut(8, MAX)[6])
    # the shipped calibration records its ring, so it serves a p3dx as well
    assert len(sensor_model_from_spec("calibrated").for_ring(p3dx).sonars) == 16
    # the mountings round-trip through JSON
    assert sensor_model_from_dict(json.loads(json.dumps(served.to_dict()))) == served
    # without recorded mountings a ring of another size cannot be matched: said in one line
    with pytest.raises(SensorModelError, match="fitted on 8 sonars whose mountings it does not record"):
        banded().for_ring(p3dx, source="m.json")
    with pytest.raises(SensorModelError, match="'bearings_rad' has 2 values; expected one per row"):
        RangeBeamSensor(banded().band_edges_m, banded().sonars, (0.0, 1.0))
