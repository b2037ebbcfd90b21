import json

import cv2
import pytest

from beliefbot.robot import read_log
from beliefbot.tools.cli import main


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    code = main(["run", "--robot", "sim:tutorial?sonar=gentle", "--steps", "120", "--seed", "3",
                 "--kidnap-at", "60", "--out", str(out)])
    assert code == 0
    return out


def test_a_short_headless_run_writes_log_video_and_metrics_and_converges(short_run, capsys):
    log = read_log(short_run / "log.jsonl")
    assert len(log.steps) == 121 and not log.truncated  # the settle step and 120 more
    assert log.header.extra["grid"] == [20, 20, 20] and log.header.extra["kidnap_at"] == 60
    # the default sonar model is the adaptive one, on the lab's ring
    from beliefbot.behaviors.runs import default_sensor
    assert log.header.extra["sensor_model"] == default_sensor().to_dict()
    assert log.header.extra["sensor_model"]["model"] == "adaptive"
    from beliefbot.maps import robot_type
    assert len(log.header.extra["sensor_model"]["base"]["sonars"]) == robot_type("p3dx-front").n_sonars
    assert all(s.true_pose is not None for s in log.steps)
    metrics = json.loads((short_run / "metrics.json").read_text())
    updates = metrics["updates"]
    assert len(updates) == 1 + 120 // 5 and [u["step"] for u in updates[:3]] == [1, 6, 11]
    summary = metrics["summary"]
    assert summary["completed"] and summary["kidnap_update"] == 12  # updates at steps 1..56 precede it
    assert summary["converged_update"] is not None and summary["converged_update"] <= 10
    # what the default model learnt, from how many of the 25 updates
    learnt = summary["sensor_learnt"]
    assert 0 < learnt["updates"] <= len(updates) and learnt["model"]["model"] == "range_beam"
    assert learnt["model"] != log.header.extra["sensor_model"]["base"]
    # which start it grew from, and the log Bayes factors against that one (its own is 0)
    assert learnt["start"] in (0, 1) and learnt["log_bayes_factors"][learnt["start"]] == 0
    assert max(learnt["log_bayes_factors"]) == 0 and len(learnt["log_bayes_factors"]) == 2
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
    out = capsys.readouterr().out.splitlines()
    lines = [line for line in out if line.startswith("update")]
    written = json.loads((short_run / "metrics.json").read_text())
    metrics = written["updates"]
    assert len(lines) == len(metrics)
    from beliefbot.behaviors.runs import replay

    result = replay(short_run / "log.jsonl")
    assert [u.best_pose.to_list() for u in result.updates] == [u["best_pose"] for u in metrics]
    assert [u.quality.mass_near_truth for u in result.updates] == [u["mass_near_truth"] for u in metrics]
    assert result.summary.kidnap_update == 12
    # the replay learns what the run learnt, and its last line says so
    learnt = written["summary"]["sensor_learnt"]
    assert result.sensor_learnt == learnt
    other = 1 - learnt["start"]
    assert out[-1].endswith(f"; the sonar model learnt from {learnt['updates']} updates, in use: start "
                            f"{learnt['start']} (log Bayes factors against it: start {other} "
                            f"{learnt['log_bayes_factors'][other]:.1f})")


def test_metrics_and_replays_carry_the_sub_cell_estimate(short_run, capsys):
    updates = json.loads((short_run / "metrics.json").read_text())["updates"]
    for u in updates:
        cov = u["covariance"]
        assert len(u["estimate"]) == 3 and len(cov) == 3 and all(len(row) == 3 for row in cov)
        assert all(cov[i][i] > 0 and cov[i][j] == cov[j][i] for i in range(3) for j in range(3))
        assert 0 < u["estimate_mass"] <= 1
    # once localized, the estimate lies within a cell (0.25 m) of the best cell's centre
    late = updates[8:12]
    assert all(abs(u["estimate"][0] - u["best_pose"][0]) < 0.25 for u in late)
    capsys.readouterr()
    assert main(["replay", str(short_run / "log.jsonl")]) == 0
    first = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("update"))
    assert "estimate (" in first and " sd (" in first


def test_a_replay_cut_off_before_the_kidnapping_says_the_run_ended_first(short_run, tmp_path, capsys):
    lines = (short_run / "log.jsonl").read_text().splitlines()
    cut = tmp_path / "cut.jsonl"
    cut.write_text("\n".join(lines[:1 + 55]) + "\n")  # the header and steps 0..54; the kidnap was at 60
    capsys.readouterr()
    assert main(["replay", str(cut)]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert "ended before its kidnapping (planned before step 60)" in last and "recovered" not in last
    # a cut just after the kidnapping sees it
    after = tmp_path / "after.jsonl"
    after.write_text("\n".join(lines[:1 + 62]) + "\n")
    assert main(["replay", str(after)]) == 0
    assert "kidnapped before update 12" in capsys.readouterr().out.splitlines()[-1]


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
    (["run", "--seed", "-1", "--steps", "5"], "argument --seed: '-1': expected a seed"),
    (["run", "--fps", "0", "--steps", "5"], "argument --fps: '0': expected a positive number"),
    (["run", "--robot", "tcp://127.0.0.1:1", "--steps", "5"], "cannot open tcp://127.0.0.1:1"),
    (["run", "--robot", "sim:tutorial?sonar_rays=0", "--steps", "5"], "sonar_rays"),
    (["run", "--robot", "replay:x.jsonl", "--steps", "5"], "use `beliefbot replay LOG`"),
    (["run", "--sensor-model", "/bin/ls", "--steps", "5"], "/bin/ls: not a sensor model"),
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


def test_the_same_brain_drives_the_emulated_pioneer_over_tcp(tmp_path):
    from beliefbot.behaviors.runs import RunConfig, run
    from beliefbot.maps import Pose, load_map
    from beliefbot.sim import SonarModel
    from beliefbot.sim.emulator import TcpLink, serve

    start = Pose(1.0, 1.5, 0.3)
    with serve(load_map("tutorial"), link=TcpLink("127.0.0.1", 0), seed=0, sonar=SonarModel.ideal(), start=start,
               sip_period_s=0.05, sonar_period_s=0.01) as emulator:
        config = RunConfig(robot=f"{emulator.url}?step_duration_s=0.2", world="tutorial", steps=4,
                           update_every=2, video=False, progress=False)
        result = run(config, tmp_path)
        status = emulator.status()
        with emulator.hold() as sim:
            truth = sim.true_pose()
    assert not status.motors_enabled  # leaving the run closed the robot
    log = read_log(tmp_path / "log.jsonl")
    assert log.header.robot.startswith("tcp://") and len(log.steps) == 5
    assert all(step.true_pose is None for step in log.steps)  # a P2OS robot does not know its truth
    assert truth.distance_to(start) > 0.02                     # the wanderer moved the simulated body
    assert len(result.updates) == 3 and result.summary.final_error_m is None


def test_a_replay_needs_no_simulator_in_the_process(short_run):
    import subprocess
    import sys

    code = ("import sys; sys.modules['pybullet'] = None  # any import of it fails\n"
            "from beliefbot.tools.cli import main\n"
            f"rc = main(['replay', {str(short_run / 'log.jsonl')!r}])\n"
            "assert 'beliefbot.sim' not in sys.modules\n"
            "sys.exit(rc)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "update   24" in done.stdout


def test_a_run_in_a_world_file_replays_from_anywhere(tmp_path, monkeypatch, capsys):
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "room.toml").write_text('size = [3.0, 2.0]\nstart = [1.0, 1.0, 0.0]\n'
                                               'boxes = [[2.0, 0.0, 3.0, 1.0]]\n')
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--robot", "sim:w/room.toml", "--steps", "10", "--no-video", "--out", "r"]) == 0
    monkeypatch.chdir("/")
    assert main(["replay", str(tmp_path / "r" / "log.jsonl")]) == 0
    # moved together with its map, a log still finds it beside itself
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    (tmp_path / "r" / "log.jsonl").rename(moved / "log.jsonl")
    (tmp_path / "w" / "room.toml").rename(moved / "room.toml")
    assert main(["replay", str(moved / "log.jsonl")]) == 0
    assert "update    2" in capsys.readouterr().out


def test_a_run_in_a_painted_room_records_the_paint_and_replays(tmp_path, capsys):
    from beliefbot.maps import load_map
    assert main(["run", "--robot", "sim:tutorial?surface=smooth", "--steps", "10", "--no-video",
                 "--out", str(tmp_path / "r")]) == 0
    header = read_log(tmp_path / "r" / "log.jsonl").header
    # the log names the room as the robot heard it: smooth walls, not the file's bubble wrap
    assert header.map_hash == load_map("tutorial", surface="smooth").content_hash
    assert header.map_hash != load_map("tutorial").content_hash
    assert main(["replay", str(tmp_path / "r" / "log.jsonl")]) == 0
    assert "update    2" in capsys.readouterr().out


@pytest.mark.parametrize("field, value, message", [
    ("grid", [20, 0, 20], "field 'grid': expected \\[nx, ny, ntheta\\]"),
    ("update_every", "x", "field 'update_every': expected a positive integer"),
    ("motion_model", {"wobble": 1}, "motion_model: unknown field 'wobble'"),
    ("sensor_model", {"model": "laser"}, "sensor_model: field 'model' is 'laser'"),
])
def test_malformed_filter_settings_in_a_header_name_the_field(short_run, tmp_path, field, value, message, capsys):
    lines = (short_run / "log.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header[field] = value
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join([json.dumps(header)] + lines[1:]) + "\n")
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and err.count("\n") == 1
    import re

    assert re.search(message, err), err


def test_run_robot_type_gives_the_filter_the_types_ring(tmp_path, capsys):
    """--robot-type p3dx: the simulated robot and the filter hear all 16 sonars (the fused
    kernel takes 8, so the filter runs on its numpy backend), and the log says which ring."""
    from beliefbot.maps import robot_type

    out = tmp_path / "p3dx"
    assert main(["run", "--robot-type", "p3dx", "--steps", "6", "--update-every", "3", "--grid", "8",
                 "--no-video", "--out", str(out)]) == 0
    log = read_log(out / "log.jsonl")
    assert log.header.geometry.same_as(robot_type("p3dx").geometry)
    assert all(len(step.sonar) == 16 for step in log.steps)
    assert len(json.loads((out / "metrics.json").read_text())["updates"]) == 3


@pytest.mark.parametrize("argv, message", [
    (["--robot-type", "p4"], "unknown robot type 'p4'; expected one of amigo, p2dx, p3at, p3dx"),
    (["--robot-type", "p3dx", "--robot", "sim:tutorial?robot=amigo"],
     "--robot-type p3dx but the robot URL says robot=amigo"),
])
def test_run_refuses_a_bad_robot_type_in_one_line(tmp_path, capsys, argv, message):
    assert main(["run", *argv, "--steps", "2", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_the_shipped_defaults_converge_and_find_the_kidnapped_robot_again(tmp_path, capsys):
    # `beliefbot run` as it ships (the simulated tutorial room, its default sonar ring and the
    # filter's default sensor model, whichever they are), told only how long, which seed and where
    out = tmp_path / "defaults"
    assert main(["run", "--steps", "150", "--seed", "0", "--out", str(out)]) == 0
    log = read_log(out / "log.jsonl")
    from beliefbot.behaviors.runs import RunConfig, default_sensor
    assert log.header.robot == RunConfig().robot
    default = default_sensor(log.header.geometry)
    assert log.header.extra["sensor_model"] == default.for_ring([s.theta for s in log.header.geometry.sonars]).to_dict()
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["completed"] and summary["updates"] == 31
    assert summary["converged_update"] is not None and summary["converged_update"] <= 10
    # kidnapped halfway, unannounced: found again within ten updates and tracked to the end
    assert summary["kidnap_update"] is not None and summary["updates_to_recover"] is not None
    assert summary["updates_to_recover"] <= 10
    assert summary["tracked_fraction"] >= 0.8 and summary["final_error_m"] < 0.3


def test_the_log_records_the_kidnapping_as_a_line_and_a_replay_scores_it_from_there(short_run, tmp_path):
    log = read_log(short_run / "log.jsonl")
    summary = json.loads((short_run / "metrics.json").read_text())["summary"]
    assert [k.step for k in log.kidnaps] == [60] and log.kidnaps[0].to.to_list() == summary["kidnapped_to"]
    # the step after it starts where the robot was put down: within one step's travel
    after = log.steps[60].true_pose
    assert abs(after.x - log.kidnaps[0].to.x) < 0.15 and abs(after.y - log.kidnaps[0].to.y) < 0.15
    # a log whose header planned no kidnapping (a kidnap from the live page) is scored from the line
    lines = (short_run / "log.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header["kidnap_at"] = None
    unplanned = tmp_path / "unplanned.jsonl"
    unplanned.write_text("\n".join([json.dumps(header)] + lines[1:]) + "\n")
    from beliefbot.behaviors.runs import replay
    assert replay(unplanned).summary.kidnap_update == 12


def test_run_and_replay_choose_the_default_sonar_model_with_one_function(short_run, tmp_path):

    from beliefbot.behaviors.brain import Hook
    from beliefbot.behaviors.runs import RunConfig, default_sensor, plan, replay
    from beliefbot.localization import sensor_model_from_spec
    from beliefbot.maps import robot_type

    # the choice: the adaptive model, started from the shipped calibration, served on each ring
    # by mounting: run's plan picks it for the lab's ring and a p3dx's 16 alike
    for kind in ("p3dx-front", "p3dx"):
        p = plan(RunConfig(robot="sim:office", robot_type=kind, video=False))
        assert p.config.sensor == default_sensor(robot_type(kind).geometry)
        assert p.config.sensor.model == "adaptive" and len(p.config.sensor.base.sonars) == robot_type(kind).n_sonars
    # the shipped calibration serves a p3dx's ring instead of refusing it
    p = plan(RunConfig(robot="sim:tutorial", robot_type="p3dx", sensor=sensor_model_from_spec("calibrated")))
    assert len(p.config.sensor.sonars) == robot_type("p3dx").n_sonars
    # a log whose header names no model (as an import's) replays with that same choice
    lines = (short_run / "log.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    del header["sensor_model"]
    bare = tmp_path / "log.jsonl"
    bare.write_text("\n".join([json.dumps(header)] + lines[1:]) + "\n")

    class Seen(Hook):
        models = []

        def on_update(self, brain, update):
            self.models.append(brain.filter.sensor)

    replay(bare, hooks=[Seen()])
    assert Seen.models and set(Seen.models) == {default_sensor()}
    assert Seen.models[0] != sensor_model_from_spec("lab")
