import json
import math

import pytest

from beliefbot.behaviors.experiments import (EXPERIMENTS, conditions, experiment, experiment_sweep,
                                             stationary_trace, table)
from beliefbot.behaviors.records import Record
from beliefbot.behaviors.runs import DEFAULT_GRID, RunConfig
from beliefbot.behaviors.scoring import RunSummary
from beliefbot.localization import GaussianSensor
from beliefbot.tools.cli import main


def test_the_lab_s_experiments_are_built_in_sweeps_with_today_s_conditions():
    assert set(EXPERIMENTS) == {"resolution", "worlds", "sigma", "stationary"}
    res = conditions("resolution")
    assert {k: c.grid for k, c in res.items()} == {"grid 10": (10, 10, 10), "grid 20": (20, 20, 20),
                                                   "grid 30": (30, 30, 30)}
    assert all(c.steps == 500 and c.robot == "sim:tutorial" and c.kidnap_at == "auto" for c in res.values())
    assert {k: c.robot for k, c in conditions("worlds").items()} == {
        "tutorial": "sim:tutorial", "shannon": "sim:shannon", "empty": "sim:empty"}
    assert {k: c.sensor for k, c in conditions("sigma").items()} == {
        f"sigma {s:g} m": GaussianSensor(sigma_m=s) for s in (0.1, 0.25, 0.5, 1.0)}
    stay = conditions("stationary")["stationary"]
    assert (stay.behavior, stay.update_every, stay.kidnap_at, stay.steps) == ("stay", 1, None, 40)
    assert res["grid 20"] == RunConfig(robot="sim:tutorial", grid=DEFAULT_GRID, steps=500, video=False,
                                       progress=False)
    assert experiment_sweep("resolution").seeds == tuple(range(10))
    assert experiment_sweep("worlds", seeds=[4], steps=30).jobs()[2].fields["steps"] == 30


def test_parallel_runs_give_the_same_records_as_a_single_worker():
    serial = experiment("resolution", seeds=[0], steps=30, workers=1)
    parallel = experiment("resolution", seeds=[0], steps=30, workers=2)
    assert [r.condition for r in serial] == ["grid 10", "grid 20", "grid 30"]
    assert [r.to_json() for r in serial] == [r.to_json() for r in parallel]  # seeded: a process changes nothing


def summary(converged, recovered=None, kidnap=None, final=(0.1, 0.0)):
    return RunSummary(updates=50, converged_update=converged, kidnap_update=kidnap,
                      recovered_update=None if recovered is None else kidnap + recovered,
                      updates_to_recover=recovered, final_error_m=final[0], final_error_rad=final[1],
                      mean_error_m=0.2, degenerate_updates=0)


def record(label, seed, s, mass=0.5, status="ok"):
    trace = tuple({"error_m": 0.1, "error_rad": 0.0, "mass_near_truth": mass, "normalized_entropy": 0.2}
                  for _ in range(12))
    return Record(f"{label}-{seed}", label, 0, seed, {}, {}, status, None if status == "ok" else "Boom",
                  s if status == "ok" else None, trace if status == "ok" else ())


def test_table_rows_by_hand():
    records = [record("a", 0, summary(3, 5, 25)), record("a", 1, summary(31, 41, 25, (0.3, math.pi)), mass=0.3),
               record("a", 2, None, status="failed"), record("b", 0, summary(None))]
    a, b = table(records)
    assert a["runs"] == 2 and a["converged_by_30"] == 0.5 and a["recovered_within_40"] == 0.5
    assert a["median_converged_update"] == 17 and a["final_error_m"] == 0.2 and a["failed"] == 1
    assert a["final_error_deg"] == 90.0 and math.isclose(a["mass_near_truth_last10"], 0.4)
    assert b["converged_by_30"] == 0.0 and b["recovered_within_40"] is None and b["failed"] == 0


def test_a_stationary_robot_sharpens_its_belief():
    records = experiment("stationary", seeds=[0, 1], steps=12, workers=1)
    trace = stationary_trace(records)
    assert len(trace) == 13
    entropy = [t["normalized_entropy"] for t in trace]
    assert entropy[-1] < entropy[1] < entropy[0]


def test_experiment_command_prints_a_table(capsys):
    assert main(["experiment", "worlds", "--seeds", "1", "--steps", "20", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "tutorial" in out and "shannon" in out and "empty" in out and "half turn" in out


def test_experiment_command_stores_its_runs_like_a_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["experiment", "resolution", "--seeds", "2", "--steps", "20", "--workers", "1", "--out", str(out), "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["condition"] for r in rows] == ["grid 10", "grid 20", "grid 30"] and rows[0]["runs"] == 2
    records = sorted(p.name for p in (out / "runs").glob("*.json"))
    assert records == [f"c{c:03d}-s{s:04d}.json" for c in range(3) for s in range(2)]
    assert {p.name for p in (out / "plots").glob("*.png")} == {"error.png", "mass.png", "rates.png", "update_time.png"}
    summary_md = (out / "summary.md").read_text()
    assert "| grid 20 | 2 |" in summary_md and "![rates](plots/rates.png)" in summary_md
    # all there: a second time runs nothing and prints the same table
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out) == rows


@pytest.mark.parametrize("name", ["models", "filters"])
def test_a_log_study_refuses_a_cluster_engine_in_one_line(name, capsys, tmp_path):
    # the log studies replay in local processes; a cluster option would be ignored, so it is refused
    assert main(["experiment", name, "--scheduler", "tcp://127.0.0.1:8786", "--logs", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"beliefbot: experiment {name} replays logs in local processes: expected --workers N, "
                   "not --scheduler (that runs the sweeps)")
    assert not any(tmp_path.iterdir())
