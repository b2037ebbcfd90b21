import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from beliefbot.behaviors.engines import DaskEngine, LocalEngine
from beliefbot.behaviors.runs import RunConfig, plan, replay
from beliefbot.behaviors.sweep import (Record, SweepError, SweepFolder, check_sweep, load_sweep,
                                       run_config, run_sweep)
from beliefbot.localization import GaussianSensor
from beliefbot.robot import open_robot
from beliefbot.tools.cli import main

#: two short runs on a small grid: what every engine test runs
TWO_RUNS = """
name = "two"
seeds = 2
[base]
world = "tutorial"
grid = 8
steps = 16
update_every = 2
"""


def sweep_of(text: str, tmp_path: Path, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_sweep(path)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """The two-run sweep and its records as one local worker process makes them."""
    sweep = sweep_of(TWO_RUNS, tmp_path_factory.mktemp("two"))
    check_sweep(sweep)
    return sweep, [r.to_json() for r in run_sweep(sweep, LocalEngine(1))]


def test_a_sweep_file_crosses_its_fields_in_order_with_labels(tmp_path):
    sweep = sweep_of("""
label = "{world} at {grid}"
seeds = [3, 5]
[base]
steps = 40
[cross]
world = ["tutorial", "shannon"]
grid = [10, [12, 14, 16]]
""", tmp_path)
    assert [c.label for c in sweep.conditions] == ["tutorial at 10", "tutorial at [12, 14, 16]",
                                                   "shannon at 10", "shannon at [12, 14, 16]"]
    assert sweep.conditions[0].fields == {"steps": 40, "world": "tutorial", "grid": [10, 10, 10]}
    assert sweep.conditions[3].fields["grid"] == [12, 14, 16]
    jobs = sweep.jobs()
    assert [(j.condition_index, j.seed) for j in jobs] == [(c, s) for c in range(4) for s in (3, 5)]
    assert len({j.run_id for j in jobs}) == 8
    assert sweep.name == "s"


def test_written_conditions_cross_with_cross_and_take_base_fields(tmp_path):
    sweep = sweep_of("""
seeds = 1
[base]
steps = 30
grid = 10
[cross]
update_every = [1, 5]
[[conditions]]
label = "wander"
[[conditions]]
label = "stay"
behavior = "stay"
grid = 6
""", tmp_path)
    labels = [c.label for c in sweep.conditions]
    assert labels == ["wander update_every 1", "wander update_every 5", "stay update_every 1", "stay update_every 5"]
    assert sweep.conditions[2].fields == {"steps": 30, "grid": [6, 6, 6], "behavior": "stay", "update_every": 1}


def test_fields_become_a_run_config_and_a_sim_url(tmp_path):
    fields = {"world": "shannon", "grid": [10, 12, 14], "sonar": {"sigma_m": 0.03, "rays": 7},
              "sim": {"noise": "off"}, "sensor": {"model": "gauss", "sigma_m": 0.25}, "kidnap_at": False,
              "update_every": 3, "steps": 50, "start": "map", "behavior": "stay"}
    config = run_config(fields, 7, tmp_path)
    assert config == RunConfig(robot="sim:shannon?sonar_sigma_m=0.03&sonar_rays=7&noise=off", grid=(10, 12, 14),
                               update_every=3, steps=50, seed=7, sensor=GaussianSensor(sigma_m=0.25),
                               kidnap_at=None, start="map", behavior="stay", video=False, progress=False)
    # the knobs reach the simulator
    with open_robot(config.robot) as robot:
        assert robot.sim.sonar_model.rays == 7
    preset = run_config({"sonar": "realistic", "robot_type": "p3dx"}, 0, tmp_path)
    if "robot_type" in RunConfig.__dataclass_fields__:
        assert preset.robot == "sim:tutorial?sonar=realistic" and preset.robot_type == "p3dx"
    else:  # this version's runs take the robot type from the simulated robot's URL
        assert preset.robot == "sim:tutorial?sonar=realistic&robot=p3dx"


def test_relative_map_and_model_files_are_read_beside_the_sweep_file(tmp_path):
    (tmp_path / "model.json").write_text(json.dumps({"model": "gauss", "sigma_m": 0.3}))
    world = Path(__file__).parent.parent / "maps" / "worlds" / "shannon.toml"
    (tmp_path / "room.toml").write_text(world.read_text())
    config = run_config({"world": "room.toml", "sensor": "model.json"}, 0, tmp_path)
    assert config.robot == f"sim:{tmp_path / 'room.toml'}"
    assert config.sensor == GaussianSensor(sigma_m=0.3)


def test_named_sensor_models_win_over_a_folder_of_that_name_beside_the_sweep(tmp_path):
    from beliefbot.localization.sensor import LAB_SENSOR, sensor_model_from_spec
    (tmp_path / "lab").mkdir()  # docs/ holds a lab/ folder of pictures beside the example sweep
    assert run_config({"sensor": "lab"}, 0, tmp_path).sensor == LAB_SENSOR
    assert run_config({"sensor": "calibrated"}, 0, tmp_path).sensor == sensor_model_from_spec("calibrated")


@pytest.mark.parametrize("text, message", [
    ("seed = 3", r"s.toml: unknown key 'seed'; expected some of name"),
    ("[base]\ngrdi = 20", r"s.toml: \[base\]: unknown key 'grdi'; expected some of .*grid"),
    ("[base]\nrobot = 'sim:tutorial'", r"\[base\]: key 'robot' is not a sweep field: name the world"),
    ("[cross]\ngrid = 20", r"\[cross\] key 'grid': expected a non-empty list"),
    ("[cross]\ngrid = [20, 'x']", r"\[cross\]: key 'grid': expected K .* got 'x'"),
    ("[[conditions]]\nsteps = -1", r"\[\[conditions\]\] 1: key 'steps': expected a positive integer, got -1"),
    ("[[conditions]]\nlabel = 'a'\n[[conditions]]\nlabel = 'a'", r"conditions 1 and 2 are both labelled 'a'"),
    ("seeds = 0", r"key 'seeds': expected a count N >= 1"),
    ("label = '{wrold}'\n[cross]\nworld = ['empty']", r"key 'label': '\{wrold\}' names 'wrold'"),
    ("[base]\nkidnap_at = 'never'", r"key 'kidnap_at': expected a step >= 1, \"auto\" or false"),
    ("[base\n", r"s.toml: not TOML"),
    ("[base]\nlog = 'a.jsonl'\nsteps = 3", r"\[\[conditions\]\] 1: key 'steps' does not go with 'log'"),
])
def test_a_malformed_sweep_file_names_the_bad_key(tmp_path, text, message):
    with pytest.raises(SweepError, match=message):
        sweep_of(text, tmp_path)


@pytest.mark.parametrize("text, message", [
    ("[base]\nworld = 'nowhere'", r"condition 's': .*nowhere"),
    ("[base]\nsonar = { sigma_m = 0.03, beams = 3 }", r"condition 's': .*unknown parameter 'sonar_beams'"),
    ("[base]\nsensor = 'missing.json'", r"condition 's': .*missing.json"),
    ("[base]\nsteps = 10\nkidnap_at = 20", r"condition 's': .*kidnap-at 20: expected a step in 1..10"),
    ("seeds = [0, 1]\n[base]\nlog = 'runs/s{seed}/log.jsonl'", r"condition 's': key 'log': .*runs/s0/log.jsonl: no "
                                                              r"such run log"),
    ("[base]\nlog = 'runs/{world}/log.jsonl'", r"condition 's': key 'log': .*only \{seed\} may be named"),
])
def test_a_sweep_is_checked_as_its_runs_would_be_before_any_runs(tmp_path, text, message):
    with pytest.raises(SweepError, match=message):
        check_sweep(sweep_of(text, tmp_path))


def test_the_command_refuses_a_bad_key_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[cross]\ngrids = [10, 20]\n")
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'grids'" in err and "bad.toml" in err


def test_asking_for_dask_without_distributed_says_what_to_install(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(TWO_RUNS)
    # a None entry in sys.modules makes `import distributed` fail as if it were not installed
    code = ("import sys; sys.modules['distributed'] = None; from beliefbot.tools.cli import main; "
            f"sys.exit(main(['sweep', {str(path)!r}, '--dask-local', '1']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "beliefbot: error: the Dask engine needs the distributed package: pip install beliefbot[cluster]"]


def test_records_hold_config_summary_and_trace_and_no_times(two_runs):
    sweep, texts = two_runs
    records = [Record.from_json(t, "record") for t in texts]
    assert [r.seed for r in records] == [0, 1] and all(r.status == "ok" for r in records)
    r = records[0]
    assert r.config == {"world": "tutorial", "grid": [8, 8, 8], "steps": 16, "update_every": 2}
    # every setting, the defaults the file did not set included (the sonar model's for its grid)
    defaults = plan(RunConfig(grid=(8, 8, 8))).config
    assert r.settings["robot"] == "sim:tutorial" and r.settings["grid"] == [8, 8, 8] and "seed" not in r.settings
    assert r.settings["sensor"] == defaults.sensor.to_dict() and r.settings["motion"] == defaults.motion.to_dict()
    assert (r.settings["kidnap_at"], r.settings["start"]) == (defaults.kidnap_at, defaults.start)
    # a settle update, then one every 2 steps
    assert len(r.trace) == 1 + 16 // 2 == r.summary.updates
    assert [t["step"] for t in r.trace] == [1, 3, 5, 7, 9, 11, 13, 15, 17]
    assert r.summary.final_error_m == r.trace[-1]["estimate_error_m"]  # the quality figures score the estimate
    body = json.loads(texts[0])
    assert not {"host", "pid", "wall_s", "time", "started"} & set(body)
    assert texts[0] != texts[1]  # two seeds, two runs


def test_kept_logs_replay_to_the_records_and_a_sweep_can_replay_them(two_runs, tmp_path):
    sweep, texts = two_runs
    folder = SweepFolder(tmp_path / "out")
    folder.open(sweep)
    records = run_sweep(sweep, LocalEngine(1), folder=folder, keep_logs=True)
    assert [r.to_json() for r in records] == texts  # keeping the logs changes nothing in the records
    for r in records:
        replayed = replay(tmp_path / "out" / "logs" / r.run_id / "log.jsonl")
        assert [u.best_pose.to_list() for u in replayed.updates] == [t["best_pose"] for t in r.trace]
        assert replayed.summary == r.summary
        assert (tmp_path / "out" / "logs" / r.run_id / "report.html").is_file()  # each kept run's page
    replays = sweep_of("""
seeds = 2
[base]
log = "out/logs/c000-s{seed:04d}/log.jsonl"
[[conditions]]
label = "as recorded"
[[conditions]]
label = "beam"
sensor = "beam"
grid = 10
""", tmp_path, "replays.toml")
    check_sweep(replays)
    same_a, same_b, beam_a, beam_b = run_sweep(replays, LocalEngine(1))
    for again, original in ((same_a, records[0]), (same_b, records[1])):
        assert again.trace == original.trace and again.summary == original.summary
        assert again.settings == {"log": "out/logs/c000-s{seed:04d}/log.jsonl", "grid": None, "update_every": None,
                                  "sensor": None, "motion": None}
    for again, original in ((beam_a, records[0]), (beam_b, records[1])):
        assert [t["true_pose"] for t in again.trace] == [t["true_pose"] for t in original.trace]
        assert [t["best_pose"] for t in again.trace] != [t["best_pose"] for t in original.trace]
        assert again.settings["sensor"]["model"] == "beam" and again.settings["grid"] == [10, 10, 10]


def test_a_dask_local_cluster_gives_the_local_engines_records_bit_for_bit(two_runs):
    sweep, texts = two_runs
    with DaskEngine(local_workers=2) as engine:
        records = run_sweep(sweep, engine)
    assert [r.to_json() for r in records] == texts


def test_a_worker_killed_during_a_run_costs_that_run_which_is_retried(two_runs, tmp_path):
    sweep, texts = two_runs
    killed = []

    def kill_first(run_id, pid):
        if not killed:
            killed.append(run_id)
            os.kill(pid, signal.SIGKILL)

    folder = SweepFolder(tmp_path / "out")
    folder.open(sweep)
    records = run_sweep(sweep, LocalEngine(1, on_start=kill_first), folder=folder)
    assert [r.to_json() for r in records] == texts
    timings = folder.timings()
    assert [(t["run"], t["status"]) for t in timings] == [(killed[0], "died"), (killed[0], "ok"),
                                                          (sweep.jobs()[1].run_id, "ok")]
    assert timings[0]["exitcode"] == -signal.SIGKILL
    assert all(t["updates"] == 9 and 0 < t["filter_update_s"] < t["wall_s"] / 9 for t in timings[1:])


def test_a_dask_worker_killed_during_a_run_costs_that_run_which_is_retried(two_runs):
    sweep, texts = two_runs
    killed = []
    with DaskEngine(local_workers=1) as engine:
        client = engine.client

        def kill_the_busy_worker():
            deadline = time.monotonic() + 60
            while not killed and time.monotonic() < deadline:
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    killed.append(client.run(os.getpid, workers=busy)[busy[0]])
                    os.kill(killed[0], signal.SIGKILL)
                time.sleep(0.02)

        killer = threading.Thread(target=kill_the_busy_worker)
        killer.start()
        attempts = list(engine.run(sweep.jobs()[:1]))
        killer.join()
        assert killed and killed[0] not in client.run(os.getpid).values()  # the nanny started a new one
    assert [a.record for a in attempts] == texts[:1]


def test_a_worker_that_always_dies_fails_its_run_and_the_sweep_goes_on(two_runs):
    sweep, _ = two_runs
    first = sweep.jobs()[0].run_id

    def kill(run_id, pid):
        if run_id == first:
            os.kill(pid, signal.SIGKILL)

    records = run_sweep(sweep, LocalEngine(1, max_attempts=2, on_start=kill))
    assert records[0].status == "failed" and "died (exit code -9) in each of 2 attempts" in records[0].error
    assert records[1].status == "ok"


def test_a_run_failing_for_its_own_reason_is_recorded_and_the_sweep_goes_on(tmp_path):
    # not checked first, so that the missing model file is met by the run itself
    sweep = sweep_of("""
seeds = 1
[base]
grid = 6
steps = 4
[[conditions]]
label = "fine"
[[conditions]]
label = "broken"
sensor = "gone.json"
""", tmp_path)
    folder = SweepFolder(tmp_path / "out")
    folder.open(sweep)
    records = run_sweep(sweep, LocalEngine(1), folder=folder)
    assert [r.status for r in records] == ["ok", "failed"]
    assert records[1].error.startswith("SensorModelError: gone.json") and records[1].trace == ()
    assert set(folder.records()) == {r.run_id for r in records}
    # a failed run is a result: resuming does not run it again, unless asked to
    again = run_sweep(sweep, LocalEngine(1), folder=folder)
    assert again == records and len(folder.timings()) == 2
    retried = run_sweep(sweep, LocalEngine(1), folder=folder, retry_failed=True)
    assert retried == records and [t["run"] for t in folder.timings()[2:]] == [records[1].run_id]


def test_a_sweep_folder_has_an_index_page_linking_its_runs_reports_and_figures(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("seeds = 2\n[base]\ngrid = 6\nsteps = 4\n")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--keep-logs"]) == 0
    page = (out / "index.html").read_text()
    for run_id in ("c000-s0000", "c000-s0001"):
        assert f'href="logs/{run_id}/report.html"' in page and (out / "logs" / run_id / "report.html").is_file()
    figures = sorted((out / "plots").glob("*.png"))
    assert figures and all(f'src="plots/{f.name}"' in page for f in figures)


def test_a_folder_of_another_sweep_is_refused_unless_restarted(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text("seeds = 1\n[base]\ngrid = 6\nsteps = 4\n")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    record = out / "runs" / "c000-s0000.json"
    assert record.exists() and (out / "runs.csv").exists() and (out / "summary.md").exists()
    path.write_text("seeds = 1\n[base]\ngrid = 6\nsteps = 5\n")
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds the results of another sweep" in err and "--restart" in err
    assert "condition 's' changed" in err
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--no-plots", "--restart"]) == 0
    assert Record.from_json(record.read_text(), "r").config["steps"] == 5


def test_a_folder_is_refused_when_a_model_file_the_sweep_names_has_changed(tmp_path):
    (tmp_path / "model.json").write_text(json.dumps({"model": "gauss", "sigma_m": 0.3}))
    sweep = sweep_of("seeds = 1\n[base]\nsensor = 'model.json'\n", tmp_path)
    SweepFolder(tmp_path / "out").open(sweep)
    SweepFolder(tmp_path / "out").open(sweep)  # the same sweep: taken up again
    (tmp_path / "model.json").write_text(json.dumps({"model": "gauss", "sigma_m": 0.4}))
    with pytest.raises(SweepError, match=r"another sweep \(condition 's' changed\)"):
        SweepFolder(tmp_path / "out").open(sweep)


def test_a_sweep_killed_midway_resumes_running_only_the_missing_runs(tmp_path):
    path = tmp_path / "six.toml"
    path.write_text("seeds = 6\n[base]\ngrid = 8\nsteps = 60\nupdate_every = 2\n")
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-m", "beliefbot.tools.cli", "sweep", str(path), "--out", str(out),
                              "--workers", "1", "--no-plots"], start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while not list((out / "runs").glob("c*.json")) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        os.killpg(child.pid, signal.SIGKILL)  # the sweep and its worker, as a power cut would
        child.wait()
    kept = {p.name: p.read_bytes() for p in (out / "runs").glob("c*.json")}
    assert 1 <= len(kept) < 6, "the kill should land mid-way"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    sessions = {}
    for t in SweepFolder(out).timings():
        sessions.setdefault(t["session"], []).append(t["run"])
    *_, second = sessions.values()
    assert sorted(second) == sorted(f"c000-s{s:04d}" for s in range(6) if f"c000-s{s:04d}.json" not in kept)
    assert all((out / "runs" / name).read_bytes() == data for name, data in kept.items())
    assert len(list((out / "runs").glob("c*.json"))) == 6
    assert len((out / "runs.csv").read_text().splitlines()) == 7


def test_conditions_that_differ_only_in_the_filter_see_the_same_robot_path(tmp_path):
    sweep = sweep_of("""
seeds = [3]
[base]
steps = 40
update_every = 4
[[conditions]]
label = "coarse gauss"
grid = 8
sensor = { model = "gauss", sigma_m = 0.25 }
[[conditions]]
label = "fine beam"
grid = 12
sensor = "beam"
""", tmp_path)
    coarse, fine = run_sweep(sweep, LocalEngine(1))
    assert [t["true_pose"] for t in coarse.trace] == [t["true_pose"] for t in fine.trace]
    assert coarse.summary.kidnap_update == fine.summary.kidnap_update == 5
    assert [t["best_pose"] for t in coarse.trace] != [t["best_pose"] for t in fine.trace]


def test_the_readme_s_example_sweep_file_is_a_valid_sweep():
    sweep = load_sweep(Path(__file__).parent.parent / "docs" / "sweep-rings.toml")
    check_sweep(sweep)
    rings = ("gentle ring, lab model", "realistic ring, lab model", "realistic ring, calibrated")
    assert [c.label for c in sweep.conditions] == [f"{ring}, grid {k}" for ring in rings for k in (10, 20, 30)]
    assert len(sweep.jobs()) == 9 * 8
