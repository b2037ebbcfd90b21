import json

import cv2
import numpy as np
import pytest

from beliefbot.robot import read_log
from beliefbot.tools.cli import main


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    code = main(["run", "--steps", "120", "--seed", "3", "--kidnap-at", "60", "--out", str(out)])
    assert code == 0
    return out


def test_a_short_headless_run_writes_log_video_and_metrics_and_converges(short_run, capsys):
    log = read_log(short_run / "log.jsonl")
    assert len(log.steps) == 121 and not log.truncated  # the settle step and 120 more
    assert log.header.extra["grid"] == [20, 20, 20] and log.header.extra["kidnap_at"] == 60
    assert all(s.true_pose is not None for s in log.steps)
    metrics = json.loads((short_run / "metrics.json").read_text())
    updates = metrics["updates"]
    assert len(updates) == 1 + 120 // 5 and [u["step"] for u in updates[:3]] == [1, 6, 11]
    summary = metrics["summary"]
    assert summary["completed"] and summary["kidnap_update"] == 12  # updates at steps 1..56 precede it
    assert summary["converged_update"] is not None and summary["converged_update"] <= 10
    # the metrics' truth is the log's truth at those steps
    for u in updates:
        assert u["true_pose"] == log.steps[u["step"] - 1].true_pose.to_list()
    cap = cv2.VideoCapture(str(short_run / "belief.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(updates)
    ok, frame = cap.read()
    assert ok and frame.shape[1] > 600
    last = cv2.imread(str(short_run / "belief.png"))
    assert last.shape == frame.shape


def test_replay_reproduces_the_live_estimates(short_run, capsys):
    capsys.readouterr()
    assert main(["replay", str(short_run / "log.jsonl")]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("update")]
    metrics = json.loads((short_run / "metrics.json").read_text())["updates"]
    assert len(lines) == len(metrics)
    from beliefbot.behaviors.runs import replay

    result = replay(short_run / "log.jsonl")
    assert [u.best_pose.to_list() for u in result.updates] == [u["best_pose"] for u in metrics]
    assert [u.quality.mass_near_truth for u in result.updates] == [u["mass_near_truth"] for u in metrics]
    assert result.kidnap_update == 12


def test_replay_with_another_grid_and_a_video(short_run, tmp_path, capsys):
    video = tmp_path / "replay.mp4"
    assert main(["replay", str(short_run / "log.jsonl"), "--grid", "10", "--video", str(video)]) == 0
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 25


def exit_code(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


@pytest.mark.parametrize("argv, message", [
    (["run", "--world", "atlantis", "--steps", "5"], "unknown world 'atlantis'"),
    (["run", "--grid", "20x20", "--steps", "5"], "argument --grid: grid '20x20'"),
    (["run", "--robot", "tcp://127.0.0.1:1", "--kidnap-at", "3", "--steps", "5"], "only a simulated robot"),
    (["run", "--robot", "sim:shannon", "--world", "tutorial", "--steps", "5"], "not the simulated robot's world"),
    (["run", "--sensor-model", "beam", "--sigma", "0.3", "--steps", "5"], "--sigma goes with"),
    (["run", "--sensor-model", "nope.json", "--steps", "5"], "nope.json: cannot read sensor model"),
    (["replay", "missing.jsonl"], "missing.jsonl: no such log file"),
    (["run", "--steps", "0"], "argument --steps: '0': expected a positive integer"),
])
def test_bad_arguments_give_one_clear_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert exit_code(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "runs").exists()  # nothing half-made


def test_an_existing_out_folder_is_refused(tmp_path, capsys):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("keep me")
    assert main(["run", "--steps", "5", "--out", str(tmp_path / "busy")]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert (tmp_path / "busy" / "x").read_text() == "keep me"
