"""The benchmarks page: exactly what the generator makes of the stored bench JSON, every row with
its command and baseline, the stored files checked where they are read, and a real capture."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from beliefbot.tools import benchdoc
from beliefbot.tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "benchmarks.md"
STORED = ROOT / "docs" / "bench"


def table_rows(text: str) -> list[list[str]]:
    """The cells of each row of the page's table (not its header), split on unescaped bars."""
    start = text.index("\n".join(benchdoc.HEADER))
    rows = []
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]])
    return rows


def test_the_page_is_what_the_stored_json_makes():
    assert PAGE.read_text() == benchdoc.render(benchdoc.load(STORED)), \
        "docs/benchmarks.md is stale: run `beliefbot benchdoc`"


def test_every_row_has_its_command_and_baseline():
    stored = benchdoc.load(STORED)
    rows = table_rows(PAGE.read_text())
    assert len(rows) == len(benchdoc.ROWS)
    for cells, row in zip(rows, benchdoc.ROWS):
        command, measures, figure, baseline = cells
        assert command == "`beliefbot bench " + " ".join(benchdoc.BENCHES[row.bench]) + "`"
        assert measures and figure and baseline
        assert baseline.startswith(row.against)
        if row.bench in stored:
            # the stored output was made by the command the row names
            assert stored[row.bench]["command"] == command.strip("`") + " --json"
            assert figure != benchdoc.NOT_MEASURED
        else:
            assert figure == benchdoc.NOT_MEASURED


def test_stored_benches_say_their_machine_and_date():
    stored = benchdoc.load(STORED)
    assert stored, "no stored bench under docs/bench"
    page = PAGE.read_text()
    for key, record in stored.items():
        machine = record["machine"]
        assert machine["cpu"] and machine["cores"] >= 1 and len(machine["load_average_before"]) == 3
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", record["date"])
        day, clock = record["date"].removesuffix("+00:00").split("T")
        assert f"| `{key}` | {day} {clock} | {machine['cpu']} | {machine['cores']} |" in page
        if machine["load_average_before"][0] > machine["cores"]:
            assert f"`{key}`" in page.split("**The machine was loaded** for ")[1].split(":")[0]


def test_a_figure_is_formatted_from_the_json_as_written():
    record = benchdoc.load(STORED).get("estimator")
    if record is None:
        pytest.fail("docs/bench/estimator.json is missing (beliefbot benchdoc --run estimator)")
    f = record["figures"]
    row = next(r for r in table_rows(PAGE.read_text()) if r[0] == "`beliefbot bench estimator`")
    assert row[2] == f"{f['update_us']:.3g} us"
    assert row[3].endswith(f"**{round(f['loop_update_us'] / f['update_us'])}x**")


def test_a_stored_file_missing_a_figure_is_one_error_naming_it(tmp_path):
    folder = tmp_path / "bench"
    folder.mkdir()
    record = json.loads((STORED / "estimator.json").read_text())
    del record["figures"]["update_us"]
    (folder / "estimator.json").write_text(json.dumps(record))
    with pytest.raises(benchdoc.BenchDocError, match=r"estimator.json: no figure 'update_us'"):
        benchdoc.render(benchdoc.load(folder))


@pytest.mark.parametrize("content, message", [
    ("not json", "not a stored bench"),
    ('{"format": "other"}', 'expected "format": "beliefbot-bench"'),
    ('{"format": "beliefbot-bench", "bench": "maps"}', "'maps' is not one of .* named as its file"),
    ('{"format": "beliefbot-bench", "bench": "filter"}', 'no "command"'),
])
def test_load_refuses_what_is_not_a_stored_bench(tmp_path, content, message):
    (tmp_path / "filter.json").write_text(content)
    with pytest.raises(benchdoc.BenchDocError, match=message):
        benchdoc.load(tmp_path)


def test_the_command_checks_and_regenerates(tmp_path, capsys):
    folder = tmp_path / "bench"
    shutil.copytree(STORED, folder)
    page = tmp_path / "benchmarks.md"
    assert main(["benchdoc", str(page), "--bench-dir", str(folder), "--check"]) == 1
    assert "stale" in capsys.readouterr().out
    assert main(["benchdoc", str(page), "--bench-dir", str(folder)]) == 0
    assert page.read_text() == PAGE.read_text()
    assert main(["benchdoc", str(page), "--bench-dir", str(folder), "--check"]) == 0
    # a bench removed from the folder shows as not measured
    (folder / "maps.json").unlink()
    assert main(["benchdoc", str(page), "--bench-dir", str(folder), "--check"]) == 1
    assert main(["benchdoc", str(page), "--bench-dir", str(folder)]) == 0
    missing = next(line for line in page.read_text().splitlines() if line.endswith(f": {benchdoc.NOT_MEASURED}."))
    assert "`maps`" in missing.removesuffix(f": {benchdoc.NOT_MEASURED}.").split(", ")
    maps_row = next(r for r in table_rows(page.read_text()) if r[0] == "`beliefbot bench maps`")
    assert maps_row[2] == benchdoc.NOT_MEASURED


def test_user_errors(tmp_path, capsys):
    assert main(["benchdoc", str(tmp_path / "p.md"), "--bench-dir", str(tmp_path / "nowhere")]) == 2
    assert "nowhere: no such folder of stored benches" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit:
        main(["benchdoc", "--run", "maps,nonsense"])
    assert exit.value.code == 2
    err = capsys.readouterr().err
    assert "'maps,nonsense': expected 'fast' or stored benches" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p.md").exists()


def test_capture_runs_the_bench_and_stores_its_figures(tmp_path):
    path = benchdoc.capture("maps", tmp_path)
    record = json.loads(path.read_text())
    assert path == tmp_path / "maps.json" and record["command"] == "beliefbot bench maps --json"
    # the bench's own figures: a 40 m map of 50,000 points, loaded in a positive time
    f = record["figures"]
    assert f["aria_points"] == 50_000 and f["aria_size_m"] == 40.0 and f["aria_load_s_median"] > 0
    assert record["machine"]["cores"] >= 1 and record["seconds"] > 0
    assert benchdoc.load(tmp_path)["maps"] == record
