import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from beliefbot.behaviors.engines import DaskEngine, LocalEngine
from beliefbot.behaviors.records import Record, SweepFolder
from beliefbot.behaviors.runs import RunConfig, plan, replay, run
from beliefbot.behaviors.sweep import execute, run_sweep, time_filter_updates
from beliefbot.behaviors.sweep_file import Job, check_sweep
from beliefbot.localization import LocalizationError
from beliefbot.tools.cli import main
from sweep_helpers import TWO_RUNS, sweep_of


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """The two-run sweep and its records as one local worker process makes them."""
    sweep = sweep_of(TWO_RUNS, tmp_path_factory.mktemp("two"))
    check_sweep(sweep)
    return sweep, [r.to_json() for r in run_sweep(sweep, LocalEngine(1))]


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


#: a short run of the p3dx's ring of 16, its type given as a run field and so not in the sim: URL
P3DX_RUN = {"robot_type": "p3dx", "grid": [6, 6, 6], "steps": 6, "update_every": 2}


def test_the_filter_is_timed_on_the_ring_of_the_run_s_own_robot_type(tmp_path):
    # a robot opened from the URL alone would have the lab's 8 sonars, not the run's 16
    attempt = execute(Job("c000-s0000", "p3dx", 0, 0, P3DX_RUN, str(tmp_path)))
    record = Record.from_json(attempt.record, "record")
    assert record.status == "ok" and record.settings["robot_type"] == "p3dx"
    assert attempt.timing["updates"] == len(record.trace) == 1 + 6 // 2
    assert 0 < attempt.timing["filter_update_s"] < attempt.timing["wall_s"]
    assert "filter_update_error" not in attempt.timing


def test_timing_the_filter_opens_no_simulator_and_lets_its_errors_through(tmp_path):
    config = RunConfig(grid=(6, 6, 6), steps=6, update_every=2, video=False, progress=False)
    run(config, tmp_path / "run")
    log = tmp_path / "run" / "log.jsonl"
    # in a process of its own, to see which modules it loads: the log's updates, timed
    code = ("import sys; from beliefbot.behaviors.runs import RunConfig, replay; "
            "from beliefbot.behaviors.sweep import time_filter_updates; "
            f"updates = replay({str(log)!r}).updates; "
            "s = time_filter_updates(RunConfig(grid=(6, 6, 6), steps=6, update_every=2), updates); "
            "print(s > 0, 'pybullet' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.stdout.split() == ["True", "False"], done.stderr
    updates = replay(log).updates
    halved = [dataclasses.replace(u, sonar=u.sonar[:4]) for u in updates]  # 4 readings for a ring of 8
    with pytest.raises(LocalizationError, match=r"sonar reading of shape \(4,\); expected \(8,\)"):
        time_filter_updates(config, halved)


def test_a_run_whose_filter_cannot_be_timed_keeps_its_record_and_the_timing_says_why(tmp_path, monkeypatch):
    fields = {"grid": [6, 6, 6], "steps": 4, "update_every": 2}
    job = Job("c000-s0000", "s", 0, 0, fields, str(tmp_path))
    timed = execute(job)

    def fail(config, updates):
        raise RuntimeError("out of kernels")

    monkeypatch.setattr("beliefbot.behaviors.sweep.time_filter_updates", fail)
    untimed = execute(job)
    assert untimed.record == timed.record and Record.from_json(untimed.record, "r").status == "ok"
    assert untimed.timing["filter_update_s"] is None
    assert untimed.timing["filter_update_error"] == "RuntimeError: out of kernels"


def test_the_names_a_sweep_was_made_of_are_importable_from_beliefbot_behaviors_sweep_as_well():
    from beliefbot.behaviors import records, sweep, sweep_file, tables
    for name in sweep.__all__:
        home = next((m for m in (sweep_file, records, tables) if name in vars(m)), sweep)
        assert getattr(sweep, name) is getattr(home, name), name
    imported = {"Record", "SweepFolder", "Sweep", "load_sweep", "check_sweep", "fmt_value", "runs_csv"}
    assert imported <= set(sweep.__all__)
