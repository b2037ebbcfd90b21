import json
import subprocess
import sys
from dataclasses import replace

import pytest

from beliefbot.behaviors.model_study import (CALIBRATED, DEFAULT, default_models, models_table, record_logs,
                                             replay_models, scenarios, targets_table)
from beliefbot.localization import BeamSensor
from beliefbot.localization.sensor import LAB_SENSOR
from beliefbot.tools.cli import main

SHORT = replace(scenarios()["tutorial"], steps=60, kidnap_at=30)
GRIDS = {"tutorial": (20, 20, 20)}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    return record_logs(tmp_path_factory.mktemp("logs"), SHORT, [0, 1])


def test_recorded_logs_are_kept_not_simulated_again(logs):
    stamps = [p.stat().st_mtime_ns for p in logs]
    again = record_logs(logs[0].parent.parent, SHORT, [0, 1])
    assert again == logs and [p.stat().st_mtime_ns for p in again] == stamps


def test_the_models_table_is_computed_from_the_logs_alone(logs, tmp_path):
    rows = models_table(replay_models(logs, default_models(), GRIDS), {"tutorial": SHORT})
    assert [r["model"] for r in rows] == ["lab", "gauss", "beam", "calibrated", DEFAULT]
    assert all(r["runs"] == 2 and r["filter"] == "grid" for r in rows)
    # the same table in a process where the simulator cannot even be imported
    script = (
        "import sys, json; sys.modules['pybullet'] = None; sys.modules['beliefbot.sim'] = None\n"
        "from dataclasses import replace\n"
        "from pathlib import Path\n"
        "from beliefbot.behaviors.model_study import *\n"
        "sc = replace(scenarios()['tutorial'], steps=60, kidnap_at=30)\n"
        f"logs = [Path(p) for p in {[str(p) for p in logs]!r}]\n"
        "rows = models_table(replay_models(logs, default_models(), {'tutorial': (20, 20, 20)}), {'tutorial': sc})\n"
        "print(json.dumps(rows))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == json.loads(json.dumps(rows))
    # and it is the logs' readings that decide it: a log whose sonars all read "no echo" never converges
    deaf = tmp_path / "tutorial-seed0" / "log.jsonl"
    deaf.parent.mkdir()
    lines = logs[0].read_text().splitlines()
    deaf.write_text("\n".join([lines[0]] + [json.dumps({**json.loads(x), "sonar": [5.0] * 8}) for x in lines[1:]])
                    + "\n")
    row = models_table(replay_models([deaf], {"beam": BeamSensor()}, GRIDS), {"tutorial": SHORT})[0]
    assert row["converged"] == 0.0


def test_models_are_replayed_through_each_filter_and_the_default_is_the_runs(logs):
    from beliefbot.behaviors.runs import default_sensor
    outcomes = replay_models(logs, {"beam": BeamSensor(), DEFAULT: DEFAULT}, GRIDS, filters=("grid", "mcl"))
    assert [(o.filter, o.model) for o in outcomes] == [(k, m) for k in ("grid", "mcl") for m in ("beam", DEFAULT)
                                                       for _ in logs]
    rows = models_table(outcomes, {"tutorial": SHORT})
    assert [(r["filter"], r["model"]) for r in rows] == [("grid", "beam"), ("grid", DEFAULT), ("mcl", "beam"),
                                                         ("mcl", DEFAULT)]
    # the default's replay is the replay with the model run would choose, given by hand
    by_hand = replay_models(logs[:1], {"x": default_sensor()}, GRIDS)
    assert by_hand[0].summary == outcomes[len(logs)].summary
    # the cross-calibrated model is still there when asked for
    assert [o.model for o in replay_models(logs, {CALIBRATED: None}, GRIDS)] == [CALIBRATED] * 2


def test_replays_in_two_processes_are_the_replays_in_one(logs):
    models = {"beam": BeamSensor(), DEFAULT: DEFAULT}
    one = replay_models(logs, models, GRIDS, filters=("grid", "mcl"))
    seen = []
    two = replay_models(logs, models, GRIDS, filters=("grid", "mcl"), workers=2, progress=seen.append)
    assert two == one and seen == two


def test_a_log_without_a_seed_is_replayed_through_particles_once_per_seed(logs, tmp_path):
    # an import's header records no seed: its one recording is replayed with filter seeds 0, 1,
    # each the replay with that seed given by hand; the grid filter, which draws nothing, once
    from beliefbot.behaviors.runs import ReplaySettings, replay
    lines = logs[0].read_text().splitlines()
    header = json.loads(lines[0])
    header["seed"] = None
    bare = tmp_path / "imported" / "log.jsonl"
    bare.parent.mkdir()
    bare.write_text("\n".join([json.dumps(header)] + lines[1:]) + "\n")
    outcomes = replay_models([bare], {"beam": BeamSensor()}, GRIDS, filters=("grid", "mcl"), particle_seeds=2)
    assert [(o.filter, o.seed) for o in outcomes] == [("grid", 0), ("mcl", 0), ("mcl", 1)]
    for o in outcomes[1:]:
        settings = ReplaySettings(grid=GRIDS["tutorial"], sensor=BeamSensor(), filter="mcl")
        assert o.summary == replay(bare, settings, seed=o.seed).summary
    assert outcomes[1].summary != outcomes[2].summary
    # a log that records its seed is replayed with it alone, as its live run drew
    assert len(replay_models(logs[:1], {"beam": BeamSensor()}, GRIDS, filters=("mcl",), particle_seeds=2)) == 1


def test_the_table_summarises_the_replays_by_hand(logs):
    outcomes = replay_models(logs, {"lab": LAB_SENSOR}, GRIDS)
    row = models_table(outcomes, {"tutorial": SHORT})[0]
    s = [o.summary for o in outcomes]
    assert row["converged"] == sum(x.converged_update is not None and x.converged_update <= 30 for x in s) / 2
    assert row["mean_log_evidence"] == pytest.approx((s[0].mean_log_evidence + s[1].mean_log_evidence) / 2)
    assert row["recovered"] == sum(x.updates_to_recover is not None and x.updates_to_recover <= 40 for x in s) / 2


def test_targets_against_a_row_by_hand():
    row = {"world": "tutorial", "model": "m", "converged": 1.0, "tracked": 0.968, "worst_tracked": 0.9,
           "recovered": 0.95, "tracking_error_m": 0.1, "tracking_error_deg": 5.2}
    got = {t["target"]: t["met"] for t in targets_table([row], scenarios())}
    assert got == {"converged by update 30": True, "tracking updates within 0.3 m, 30 deg": False,
                   "recovered within 40 updates": True, "median tracking error [m]": True,
                   "median tracking error [deg]": False}
    office = {**row, "world": "office", "converged": 0.8, "tracked": 0.95}
    got = {t["target"]: t["met"] for t in targets_table([office], scenarios())}
    assert got == {"converged by update 100": True, "tracking updates within 0.3 m, 30 deg": True}


def test_bad_worlds_are_one_line_errors(capsys):
    assert main(["experiment", "models", "--worlds", "tutorial,moon"]) == 2
    assert "--worlds tutorial,moon: expected some of tutorial, shannon, office" in capsys.readouterr().err
    assert main(["experiment", "models", "--filters", "grid,kalman"]) == 2
    assert "--filters grid,kalman: expected some of grid, mcl" in capsys.readouterr().err
    assert main(["experiment", "models", "--imported", "/nonexistent/log.jsonl"]) == 2
    assert "--imported /nonexistent/log.jsonl: no such log file" in capsys.readouterr().err


def test_the_default_is_checked_against_its_rivals_by_hand():
    from beliefbot.behaviors.model_study import default_checks

    def row(world, model, tracked, error):
        return {"world": world, "filter": "grid", "model": model, "tracked": tracked, "tracking_error_m": error}
    rows = [row("w", "beam", 0.990, 0.050), row("w", "calibrated", 0.995, 0.040), row("w", DEFAULT, 0.981, 0.054),
            row("x", "beam", 0.90, 0.10), row("x", DEFAULT, 0.95, 0.12), row("x", "calibrated", 0.5, None)]
    got = {(c["world"], c["against"]): (c["met"], c["strict"])
           for c in default_checks(rows, {"beam": ("w", "x"), "calibrated": ("w",)})}
    # w: 0.981 >= 0.990 - 0.01 and 0.054 <= 1.1 x 0.050, but worse than both; against calibrated
    # 0.054 > 1.1 x 0.040; x: 0.12 > 1.1 x 0.10; calibrated is not judged in x
    assert got == {("w", "beam"): (True, False), ("w", "calibrated"): (False, False), ("x", "beam"): (False, False)}
