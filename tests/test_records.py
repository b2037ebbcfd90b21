import json

import pytest

from beliefbot.behaviors.records import Record, SweepFolder
from beliefbot.behaviors.sweep_file import SweepError
from beliefbot.tools.cli import main
from sweep_helpers import sweep_of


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


def _record(run_id: str = "c000-s0000") -> Record:
    return Record(run_id, "s", 0, 0, {"grid": [6, 6, 6]}, {"steps": 4}, "failed", "RunError: no", None, ())


def test_a_record_reads_back_from_its_json_as_it_was():
    record = _record()
    text = record.to_json()
    assert text.endswith("\n") and text.count("\n") == 1  # one line per record file
    body = json.loads(text)
    assert (body["format"], body["version"], body["run"]) == ("beliefbot-sweep-record", 1, "c000-s0000")
    assert Record.from_json(text, "r") == record


@pytest.mark.parametrize("text, why", [
    ('{"format": "beliefbot-sweep-record", "version": 2}', "expected format beliefbot-sweep-record version 1"),
    (json.dumps({k: v for k, v in json.loads(_record().to_json()).items() if k != "run"}), "'run'"),
    ("[1, 2]", "'list' object has no attribute 'get'"),
    ("{", "Expecting property name"),
])
def test_a_file_that_is_not_a_record_of_this_version_is_refused_by_name(text, why):
    with pytest.raises(SweepError, match=f"^runs/x.json: not a sweep record .*{why}"):
        Record.from_json(text, "runs/x.json")


def test_a_folder_holds_the_whole_records_under_their_own_names_only(tmp_path):
    sweep = sweep_of("seeds = 1\n[base]\ngrid = 6\nsteps = 4\n", tmp_path)
    folder = SweepFolder(tmp_path / "out")
    folder.open(sweep)
    folder.write_record("c000-s0000", _record().to_json())
    (folder.runs / "c000-s0001.json").write_text(_record().to_json())  # a record under another run's name
    (folder.runs / "c000-s0002.json").write_text('{"format": "beliefbot-sweep-record"')  # cut off
    (folder.runs / ".c000-s0003.json.part").write_text("{")  # a write cut off by a kill
    assert folder.records() == {"c000-s0000": _record()}
    assert not list(folder.runs.glob(".*.part"))


def test_timings_are_appended_and_a_line_cut_off_is_skipped(tmp_path):
    folder = SweepFolder(tmp_path)
    assert folder.timings() == []
    folder.log_timing({"run": "a", "wall_s": 1.5})
    with open(tmp_path / "timings.jsonl", "a") as f:
        f.write('{"run": "b", "wa')
    assert folder.timings() == [{"run": "a", "wall_s": 1.5}]
