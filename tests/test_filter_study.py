import json

import pytest

from beliefbot.behaviors.filter_study import FilterCondition, plot, record, replay_condition, study, table
from beliefbot.behaviors.brain import Hook
from beliefbot.behaviors.runs import ReplaySettings, replay
from beliefbot.localization.mcl import MclConfig
from beliefbot.tools.cli import main

SMALL = (FilterCondition("grid 12", "grid", (12, 12, 12)), FilterCondition("mcl 300", "mcl", mcl=MclConfig(300, 300)))


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return record("shannon", 3, 60, tmp_path_factory.mktemp("logs") / "shannon-seed3")


@pytest.mark.parametrize("condition", SMALL)
def test_a_replayed_condition_scores_what_the_brains_replay_estimates(log, condition):
    # the study's own loop reads the same records as the brain's replay and runs the same filter
    mine = replay_condition(log, condition)
    settings = ReplaySettings(grid=condition.grid, filter=condition.kind, mcl=condition.mcl)
    hook = Estimates()
    theirs = replay(log, settings, hooks=[hook])
    truth = [u.true_pose for u in theirs.updates]
    estimates = hook.poses
    assert len(mine.errors) == len(theirs.updates) == 13  # updates at steps 1, 6, ..., 61
    assert mine.errors == tuple((e.distance_to(t), e.angle_to(t)) for e, t in zip(estimates, truth))
    assert mine.kidnap_update == theirs.summary.kidnap_update == 6
    assert mine.cpu_ms_per_update > 0 and mine.memory_mb > 0
    assert (mine.mean_particles == 300) if condition.kind == "mcl" else mine.mean_particles is None


class Estimates(Hook):
    """Keeps each update's estimate."""

    def __init__(self):
        self.poses = []

    def on_update(self, brain, update):
        self.poses.append(brain.filter.estimate().pose)


def test_the_table_scores_by_hand_made_errors():
    from beliefbot.behaviors.filter_study import Replayed
    good = ((1.0, 0.0),) + ((0.1, 0.0),) * 5 + ((2.0, 1.0),) + ((0.2, 0.1),) * 3
    wobbly = ((0.1, 0.0),) * 3 + ((1.3, 0.0),) + ((0.1, 0.0),) * 2 + ((0.2, 0.1),) * 4
    lost = ((1.0, 0.0),) * 10
    rows = table([Replayed("w", 0, "f", good, 6, 2.0, 1.0, None), Replayed("w", 1, "f", lost, 6, 4.0, 3.0, None)])
    wobbly_row = table([Replayed("w", 0, "f", wobbly, 6, 2.0, 1.0, None)])[0]
    assert wobbly_row["tracking_median_m"] == pytest.approx(0.1)  # updates 0..5, one of them lost
    assert wobbly_row["tracking_mean_m"] == pytest.approx(1.8 / 6)
    assert wobbly_row["lost_share"] == pytest.approx(1 / 6)
    assert len(rows) == 1
    row = rows[0]
    assert row["converged_by_30"] == 0.5
    assert row["tracking_median_m"] == pytest.approx(0.1)  # updates 1..5 of the converged run
    assert row["tracking_mean_m"] == pytest.approx(0.1)
    assert row["lost_share"] == 0.0
    assert row["recovered_within_40"] == 0.5
    assert row["final_error_m"] == pytest.approx(0.6)
    assert row["cpu_ms_per_update"] == 3.0 and row["memory_mb"] == 2.0  # mean CPU, median memory


def test_the_plot_is_a_png(tmp_path):
    rows = [{"world": "w", "filter": f, "tracking_median_m": e, "cpu_ms_per_update": c}
            for f, e, c in (("grid", 0.2, 0.5), ("mcl", 0.1, 3.0), ("none", None, 1.0))]
    plot(rows, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_experiment_filters_records_once_and_prints_a_row_per_world_and_filter(tmp_path, capsys, monkeypatch):
    import beliefbot.tools.experiment_filters as cli_module
    monkeypatch.setattr(cli_module, "study_worlds", lambda: ["shannon"])
    monkeypatch.setattr(cli_module, "study", lambda out, **kw: study(out, conditions=SMALL, **kw))
    args = ["experiment", "filters", "--seeds", "1", "--steps", "30", "--workers", "1", "--json",
            "--logs", str(tmp_path / "logs"), "--plot", str(tmp_path / "plot.png")]
    assert main(args) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["world"], r["filter"], r["runs"]) for r in rows] == [("shannon", "grid 12", 1), ("shannon", "mcl 300", 1)]
    assert (tmp_path / "plot.png").exists()
    assert json.loads((tmp_path / "logs" / "filters.json").read_text()) == rows
    stamp = (tmp_path / "logs" / "shannon-seed0" / "log.jsonl").stat().st_mtime_ns
    assert main(args) == 0  # the log is reused, not recorded again
    assert (tmp_path / "logs" / "shannon-seed0" / "log.jsonl").stat().st_mtime_ns == stamp
    again = json.loads(capsys.readouterr().out)
    scores = ("converged_by_30", "tracking_median_m", "lost_share", "recovered_within_40", "final_error_m")
    assert [[r[k] for k in scores] for r in again] == [[r[k] for k in scores] for r in rows]
    # tabulating the saved replays again gives the same table without replaying
    monkeypatch.setattr(cli_module, "study", None)
    assert main(args + ["--tabulate"]) == 0
    assert json.loads(capsys.readouterr().out) == again


def test_tabulating_without_saved_replays_is_a_one_line_error(tmp_path, capsys):
    assert main(["experiment", "filters", "--tabulate", "--logs", str(tmp_path)]) == 2
    assert "replays.json: cannot read the saved replays" in capsys.readouterr().err
