import math

from beliefbot.behaviors.experiments import conditions, experiment, stationary_trace, table
from beliefbot.behaviors.scoring import RunSummary
from beliefbot.behaviors.experiments import Outcome
from beliefbot.tools.cli import main


def test_parallel_runs_give_the_same_outcomes_as_serial_ones():
    serial = experiment("resolution", seeds=[0], steps=30, workers=1)
    parallel = experiment("resolution", seeds=[0], steps=30, workers=2)
    assert [o.label for o in serial] == ["grid 10", "grid 20", "grid 30"]
    assert serial == parallel  # seeded: a process of its own changes nothing


def summary(converged, recovered=None, kidnap=None, final=(0.1, 0.0)):
    return RunSummary(updates=50, converged_update=converged, kidnap_update=kidnap,
                      recovered_update=None if recovered is None else kidnap + recovered,
                      updates_to_recover=recovered, final_error_m=final[0], final_error_rad=final[1],
                      mean_error_m=0.2, degenerate_updates=0)


def test_table_rows_by_hand():
    trace = tuple((0.1, 0.0, 0.5, 0.2) for _ in range(12))
    outcomes = [Outcome("a", 0, summary(3, 5, 25), trace), Outcome("a", 1, summary(31, 41, 25, (0.3, math.pi)), trace),
                Outcome("b", 0, summary(None), trace)]
    rows = table(outcomes)
    a, b = rows
    assert a["runs"] == 2 and a["converged_by_30"] == 0.5 and a["recovered_within_40"] == 0.5
    assert a["median_converged_update"] == 17 and a["final_error_m"] == 0.2
    assert a["final_error_deg"] == 90.0 and a["mass_near_truth_last10"] == 0.5
    assert b["converged_by_30"] == 0.0 and b["recovered_within_40"] is None


def test_a_stationary_robot_sharpens_its_belief():
    outcomes = experiment("stationary", seeds=[0, 1], steps=12, workers=1)
    trace = stationary_trace(outcomes)
    assert len(trace) == 13
    entropy = [t["normalized_entropy"] for t in trace]
    assert entropy[-1] < entropy[1] < entropy[0]
    assert conditions("stationary")["stationary"].update_every == 1


def test_experiment_command_prints_a_table(capsys):
    assert main(["experiment", "worlds", "--seeds", "1", "--steps", "20", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "tutorial" in out and "shannon" in out and "empty" in out and "half turn" in out
