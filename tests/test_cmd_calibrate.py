import json
import math

import pytest

from beliefbot.localization import load_sensor_model
from beliefbot.tools.cli import main


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "r"
    # one ray per sonar, so the residuals are the simulator's range noise alone: sigma 5 cm
    assert main(["run", "--robot", "sim:tutorial?sonar_sigma_m=0.05&sonar_rays=1", "--steps", "150",
                 "--no-kidnap", "--no-video", "--seed", "2", "--out", str(out)]) == 0
    return out / "log.jsonl"


def test_calibrate_recovers_the_simulated_sigma(sim_log, tmp_path, capsys):
    model_path = tmp_path / "gauss.json"
    assert main(["calibrate", str(sim_log), "--model", "gauss", "--out", str(model_path),
                 "--histogram", str(tmp_path / "h.png")]) == 0
    out = capsys.readouterr().out
    assert "151 readings at true poses" in out and "z_hit" in out
    model = load_sensor_model(model_path)
    assert len(model.sigma_m) == 8
    for sigma in model.sigma_m:
        assert sigma == pytest.approx(0.05, rel=0.2)
    assert (tmp_path / "h.png").stat().st_size > 1000
    # the file is one that --sensor-model takes
    assert main(["replay", str(sim_log), "--sensor-model", str(model_path)]) == 0


def test_calibrate_a_run_without_true_poses_from_confident_estimates(sim_log, tmp_path, capsys):
    lines = sim_log.read_text().splitlines()
    stripped = [lines[0]] + [json.dumps({**json.loads(line), "true_pose": None}) for line in lines[1:]]
    real = tmp_path / "real.jsonl"
    real.write_text("\n".join(stripped) + "\n")
    assert main(["calibrate", str(real), "--model", "beam", "--out", str(tmp_path / "beam.json")]) == 0
    out = capsys.readouterr().out
    assert "at confident estimates" in out and "true poses" not in out
    beam = load_sensor_model(tmp_path / "beam.json")
    assert beam.model == "beam"
    # each reading is paired with the filter's estimate, not the truth: the estimate's position
    # error and its heading error (at the ring's typical wall range, 2.5 m here) add to the
    # simulator's 5 cm, so the fitted sigma lies above 5 cm and near their sum in quadrature,
    # taken from the run's own median tracking errors (1.5 times it: medians understate it)
    summary = json.loads((sim_log.parent / "metrics.json").read_text())["summary"]
    bound = math.hypot(0.05, summary["median_tracking_error_m"], 2.5 * summary["median_tracking_error_rad"])
    assert 0.05 < beam.sigma_hit_m < 1.5 * bound, (beam.sigma_hit_m, bound)
    # every reading of this ring is a hit (one ray, no dropouts): the blind fit explains nearly as
    # many of them as hits as the fit from the truth does, where pose errors turn few into "random"
    assert main(["calibrate", str(sim_log), "--model", "beam", "--out", str(tmp_path / "truth.json")]) == 0
    truth = load_sensor_model(tmp_path / "truth.json")
    assert beam.z_hit == pytest.approx(truth.z_hit, rel=0.1), (beam.z_hit, truth.z_hit)


def test_calibrate_refuses_a_missing_log(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "none.jsonl")]) == 2
    assert "no such log file" in capsys.readouterr().err


REALISTIC = "sonar=realistic"


@pytest.fixture(scope="module")
def realistic_logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("realistic")
    for seed in (4, 5):
        assert main(["run", "--robot", f"sim:tutorial?{REALISTIC}", "--steps", "300", "--no-kidnap", "--no-video",
                     "--seed", str(seed), "--out", str(folder / f"s{seed}")]) == 0
    return [str(folder / f"s{seed}" / "log.jsonl") for seed in (4, 5)]


@pytest.fixture(scope="module")
def truth_and_blind(realistic_logs, tmp_path_factory):
    """The same logs calibrated twice on the filter's 20^3 grid: from the true poses, and with the
    truth hidden, each sonar's reading paired with the filter's most likely cell without that
    reading (five replay-and-fit rounds, an update at every step)."""
    folder = tmp_path_factory.mktemp("truth-and-blind")
    truth, blind = folder / "truth.json", folder / "blind.json"
    assert main(["calibrate", *realistic_logs, "--model", "beam", "--grid", "20", "--out", str(truth)]) == 0
    assert main(["calibrate", *realistic_logs, "--model", "beam", "--grid", "20", "--no-truth", "--out", str(blind)]) == 0
    return load_sensor_model(truth), load_sensor_model(blind)


@pytest.mark.parametrize("name", ["z_hit", "z_max"])
def test_a_calibration_from_confident_estimates_lands_near_the_one_from_the_truth(truth_and_blind, name):
    # the hit weight and the no-echo weight within 20%, as they were on two disjoint pairs of
    # tutorial seeds and a pair of shannon seeds (z_hit +3..+9%, z_max -5..+3%)
    a, b = truth_and_blind
    assert getattr(b, name) == pytest.approx(getattr(a, name), rel=0.2), name


@pytest.mark.xfail(strict=True, reason="calibration without truth misses the 20% target for the hit sigma "
                                       "and bias (README, calibration)")
@pytest.mark.parametrize("name", ["sigma_hit_m", "bias_m"])
def test_a_calibration_from_confident_estimates_has_the_truths_hit_sigma_and_bias_within_20_percent(
        truth_and_blind, name):
    # not met: on this pair the hit sigma came out 32% high and the bias 27% off (24-34% and
    # -6..+27% over three other pairs). The filter's most likely cell is the true pose's only a
    # third of the time, and a reading paired with a neighbouring cell's nominal range carries
    # the difference between the cells; a bias and an offset of the pose along the heading
    # explain the front sonars alike, and the rounds approach the bias slowly (calibrate.ROUNDS).
    # The short weight (10-23% low over those pairs) is 12% low on this one: within the target
    # here, so it is not pinned as a failure.
    a, b = truth_and_blind
    assert getattr(b, name) == pytest.approx(getattr(a, name), rel=0.2), name


def test_calibrate_writes_a_range_dependent_model_by_default(realistic_logs, tmp_path, capsys):
    out = tmp_path / "rb.json"
    assert main(["calibrate", realistic_logs[0], "--grid", "20", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "range_beam: per band of nominal range" in text and "no wall" in text
    model = load_sensor_model(out)
    assert model.model == "range_beam" and len(model.sonars) == 8
    # the realistic ring's lobe reads short more the farther the wall: the hit bias falls with range
    biases = [sum(bands[j].bias_m for bands in model.sonars) / 8 for j in (1, 4)]
    assert biases[1] < biases[0]
    assert main(["replay", realistic_logs[1], "--sensor-model", str(out)]) == 0


def test_a_log_split_in_halves_holds_every_step_once(sim_log, tmp_path):
    from beliefbot.behaviors.calibrate import split_log
    from beliefbot.robot import read_log
    first, second = split_log(sim_log, tmp_path)
    whole, a, b = read_log(sim_log), read_log(first), read_log(second)
    assert len(a.steps) == len(whole.steps) // 2 and len(a.steps) + len(b.steps) == len(whole.steps)
    assert [list(s.sonar) for s in a.steps + b.steps] == [list(s.sonar) for s in whole.steps]
    assert a.header.map_hash == whole.header.map_hash and "kidnap_at" not in b.header.extra


def test_holdout_fits_a_sixteen_sonar_log_without_truth_and_scores_the_second_half(tmp_path, capsys):
    # a p3dx's whole ring, recorded and calibrated from the filter's estimates alone
    out = tmp_path / "p3dx"
    assert main(["run", "--robot", "sim:shannon", "--robot-type", "p3dx", "--steps", "120", "--no-kidnap",
                 "--no-video", "--seed", "1", "--out", str(out)]) == 0
    model_path = tmp_path / "half.json"
    assert main(["calibrate", str(out / "log.jsonl"), "--no-truth", "--holdout", "--rounds", "1",
                 "--out", str(model_path)]) == 0
    text = capsys.readouterr().out
    assert "mean log evidence per update on the second halves: fitted" in text
    model = load_sensor_model(model_path)
    assert model.model == "range_beam" and len(model.sonars) == 16 and len(model.bearings_rad) == 16
    # the fitted model is one the same ring's replay takes
    assert main(["replay", str(out / "log.jsonl"), "--sensor-model", str(model_path)]) == 0
    # and holdout is a calibration from estimates: said in one line otherwise
    assert main(["calibrate", str(out / "log.jsonl"), "--holdout"]) == 2
    assert "--holdout goes with --no-truth" in capsys.readouterr().err
