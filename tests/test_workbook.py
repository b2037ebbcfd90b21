import re
from pathlib import Path

import pytest

from beliefbot.tools import workbook
from beliefbot.tools.cli import build_parser, main

REPO = Path(__file__).resolve().parent.parent
LAB = REPO / "docs" / "lab.md"


def test_the_committed_workbook_matches_what_the_code_prints_now():
    pictures = {p: p.stat().st_mtime_ns for p in (LAB.parent / "lab").iterdir()}
    stale = workbook.stale_blocks(LAB)
    assert {p: p.stat().st_mtime_ns for p in (LAB.parent / "lab").iterdir()} == pictures  # wrote nothing
    assert not stale, "docs/lab.md is stale (run `beliefbot workbook --fast`); first stale block at line " \
                      f"{stale[0][0].start + 1}, which now prints:\n{stale[0][1][:2000]}"


def test_the_committed_workbook_is_complete():
    # every slow output stamped, every picture present, every "By hand:" number printed by the
    # program after it, every command line one the CLI accepts
    assert workbook.format_problems(LAB, parser_check=build_parser().parse_args) == []
    text = LAB.read_text()
    covered = set()
    for first, last in re.findall(r"^#{3} (\d+)(?:-(\d+))?\. ", text, flags=re.MULTILINE):
        covered.update(range(int(first), int(last or first) + 1))
    assert covered == set(range(1, 43))
    _, blocks = workbook.parse(text)
    assert {b.tier for b in blocks} == {"fast", "slow"}
    # the robot questions run the experiments and the runs, in the slow tier
    slow = "\n".join(b.source for b in blocks if b.tier == "slow")
    for name in ("targets", "resolution", "worlds", "stationary", "sigma"):
        assert f"beliefbot experiment {name} --seeds 3" in slow


def test_the_committed_slow_outputs_look_like_what_made_them():
    _, blocks = workbook.parse(LAB.read_text())
    by_source = {b.source: b.text for b in blocks if b.tier == "slow"}
    table = by_source["beliefbot experiment resolution --seeds 3"].splitlines()
    assert table[0].split()[:3] == ["condition", "runs", "converged_by_30"]
    assert [row.split()[:3] for row in table[1:4]] == [["grid", "10", "3"], ["grid", "20", "3"],
                                                       ["grid", "30", "3"]]
    run = by_source["beliefbot run --seed 1 --out runs/workbook/tutorial"]
    assert any(line.startswith("runs/workbook/tutorial: 101 updates;") for line in run.splitlines())
    for name in ("q29-update-00.jpg", "q30-before.jpg", "q30-kidnapped.jpg", "q30-recovered.jpg"):
        assert (LAB.parent / "lab" / name).read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG stills of the video
    assert (LAB.parent / "lab" / "q37-residuals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


SMALL = """\
# a workbook

By hand: 0.5336

```sh fast
beliefbot estimate copier
```

```text
old output
```

```python fast
print(2 + 3)
```

A slow one, with no output block yet:

```python slow
print(6 * 7)
```

```python
print("not runnable: no tier")
```
"""


def _small(tmp_path: Path, text: str = SMALL) -> Path:
    (tmp_path / "docs").mkdir(exist_ok=True)
    path = tmp_path / "docs" / "small.md"
    path.write_text(text)
    return path


def test_regenerate_rewrites_outputs_and_stamps_the_slow_tier(tmp_path):
    path = _small(tmp_path)
    report = workbook.regenerate(path)
    assert report.blocks == {"fast": 2, "slow": 1}
    text = path.read_text()
    assert "old output" not in text
    assert "```python fast\nprint(2 + 3)\n```\n\n```text\n5\n```" in text
    # the lab's published number, printed by the copier
    assert "Most likely: good (0.5336)\n```" in text
    slow = re.search(r"```python slow\nprint\(6 \* 7\)\n```\n\n```text\n42\n(.*)\n```", text)
    assert slow and workbook.STAMP.match(slow.group(1)), text
    assert slow.group(1).startswith("[slow tier: made by `beliefbot workbook` on ")
    assert 'print("not runnable: no tier")\n```\n' in text and text.count("```text") == 3
    assert (tmp_path / "runs" / "workbook").is_dir()  # where slow blocks write their runs
    # a second run changes nothing but the slow stamp's date and seconds
    before = text
    workbook.regenerate(path, tiers=("fast",))
    assert path.read_text() == before
    assert workbook.stale_blocks(path) == []
    assert workbook.format_problems(path) == []


def test_stale_outputs_and_wrong_hand_numbers_are_found(tmp_path):
    path = _small(tmp_path)
    workbook.regenerate(path)
    path.write_text(path.read_text().replace("```text\n5\n```", "```text\n6\n```")
                    .replace("By hand: 0.5336", "By hand: 0.5337 0.9863"))
    stale = workbook.stale_blocks(path)
    assert [(b.source, now) for b, now in stale] == [("print(2 + 3)", "5")]
    assert workbook.format_problems(path) == [
        "line 3: by hand 0.5337, which the program's output at line 5 does not print"]
    assert main(["workbook", str(path), "--check"]) == 1
    workbook.regenerate(path, tiers=("fast",))
    path.write_text(path.read_text().replace("By hand: 0.5337", "By hand: 0.5336"))
    assert main(["workbook", str(path), "--check"]) == 0


def test_form_problems_are_named(tmp_path):
    path = _small(tmp_path, SMALL + "\n![a still](lab/missing.png)\n\n```sh fast\nbeliefbot estimate printer\n```\n")
    problems = workbook.format_problems(path, parser_check=build_parser().parse_args)
    assert "line 19: slow block has no output" in problems
    assert "picture lab/missing.png is missing" in problems
    assert "line 29: `beliefbot estimate printer` is not a valid command line now" in problems
    path.write_text(SMALL)
    workbook.regenerate(path, tiers=("fast",))
    path.write_text(path.read_text().replace("print(6 * 7)\n```", "print(6 * 7)\n```\n\n```text\n42\n```"))
    [problem] = workbook.format_problems(path)
    assert re.fullmatch(r"line \d+: slow output does not end with its stamp line: '42'", problem)


def test_a_failing_block_leaves_the_workbook_as_it_was(tmp_path):
    path = _small(tmp_path, SMALL + "\n```sh fast\nbeliefbot maps show atlantis\n```\n")
    with pytest.raises(workbook.WorkbookError, match="`beliefbot maps show atlantis` exited with status 2"):
        workbook.regenerate(path, tiers=("fast",))
    assert path.read_text() == SMALL + "\n```sh fast\nbeliefbot maps show atlantis\n```\n"
    path.write_text(SMALL + "\n```python fast\nraise ValueError('broken block')\n```\n")
    with pytest.raises(workbook.WorkbookError, match="line 27: the python block raised ValueError: broken block"):
        workbook.regenerate(path, tiers=("fast",))
    assert "```text\n5\n```" not in path.read_text()


@pytest.mark.parametrize("text, message", [
    ("```sh fast\nls docs\n```\n", r"line 1: 'ls docs': an sh block holds beliefbot commands only"),
    ("```ruby fast\nputs 1\n```\n", r"line 1: ```ruby fast: expected one of sh fast, sh slow"),
    ("```sh fast\nbeliefbot maps list\n", r"line 1: code block without a closing ``` line"),
])
def test_malformed_workbooks_are_refused(tmp_path, text, message):
    path = _small(tmp_path, text)
    with pytest.raises(workbook.WorkbookError, match=message):
        workbook.regenerate(path)


def test_cli_errors(tmp_path, capsys):
    assert main(["workbook", str(tmp_path / "nowhere.md")]) == 2
    assert "nowhere.md: no such workbook" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit:
        main(["workbook", "--fast", "--check"])
    assert exit.value.code == 2
