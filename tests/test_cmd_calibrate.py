import json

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
    assert main(["calibrate", str(real), "--out", str(tmp_path / "beam.json")]) == 0
    out = capsys.readouterr().out
    assert "at confident estimates" in out and "true poses" not in out
    beam = load_sensor_model(tmp_path / "beam.json")
    assert beam.model == "beam" and beam.sigma_hit_m < 0.3


def test_calibrate_refuses_a_missing_log(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "none.jsonl")]) == 2
    assert "no such log file" in capsys.readouterr().err
