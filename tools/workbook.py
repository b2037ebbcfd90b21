"""The lab's workbook (docs/lab.md): a Markdown file whose commands are run and whose outputs are
rewritten from what the code prints now.

A runnable block is a fenced code block whose info string is ``sh fast``, ``sh slow``,
``python fast`` or ``python slow``. An ``sh`` block holds ``beliefbot ...`` command lines, run
in this process through the CLI's ``main``; a ``python`` block is executed in a namespace of
its own. Either way its standard output goes into the ``text`` block that follows it (made if
missing). Commands run in the workbook's project folder (the parent of its ``docs/``), so the
paths they write (``docs/lab/x.png``) are the ones the Markdown shows.

Two tiers, because the robot's experiments take minutes and the rest takes seconds:

- fast blocks (grid world, estimator, copier, patient, maps) are re-run by ``stale_blocks``
  (in a scratch copy) and must match the committed text exactly;
- slow blocks (simulated runs, experiments, stills from belief videos) are re-run only by a full
  regeneration; their output ends with a stamp line saying when, how long, and with which
  command it was made, and ``check_format`` verifies that each has one.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from beliefbot.maps.errors import BeliefbotError
from beliefbot.maps.files import write_text_atomic

TIERS = ("fast", "slow")
LANGUAGES = ("sh", "python")
#: the command that regenerates every block
REGENERATE = "beliefbot workbook"
#: where slow blocks write their runs, relative to the project folder; emptied before they run
RUNS_DIR = Path("runs") / "workbook"
STAMP = re.compile(r"^\[slow tier: made by `(?P<command>[^`]+)` on (?P<date>\d{4}-\d{2}-\d{2}) "
                   r"in (?P<seconds>\d+(?:\.\d+)?) s\]$")
_FENCE = re.compile(r"^```(?P<info>.*)$")
_HAND = re.compile(r"^By hand: (?P<numbers>.+)$")
_NUMBER = re.compile(r"-?\d+\.\d+")


class WorkbookError(BeliefbotError):
    """A workbook that cannot be parsed, or a block whose command failed."""


@dataclass
class Block:
    """One runnable block: its source lines' place in the file and its output's, if any.

    start/end: line indices of the opening and closing fences of the source; output: (start, end)
    fence indices of the text block after it, or None.
    """

    language: str
    tier: str
    source: str
    start: int
    end: int
    output: tuple[int, int] | None
    text: str | None

    @property
    def commands(self) -> list[str]:
        """An sh block's command lines."""
        return [line for line in self.source.splitlines() if line.strip()]


def parse(markdown: str, where: str = "workbook") -> tuple[list[str], list[Block]]:
    """The file's lines and its runnable blocks, in order."""
    lines = markdown.split("\n")
    fences = []
    k = 0
    while k < len(lines):
        m = _FENCE.match(lines[k])
        if m:
            close = next((j for j in range(k + 1, len(lines)) if lines[j].startswith("```")), None)
            if close is None or lines[close].strip() != "```":
                raise WorkbookError(f"{where}: line {k + 1}: code block without a closing ``` line")
            fences.append((k, close, m.group("info").strip()))
            k = close + 1
        else:
            k += 1
    blocks = []
    for n, (start, end, info) in enumerate(fences):
        words = info.split()
        if len(words) != 2 or words[1] not in TIERS:
            continue
        if words[0] not in LANGUAGES:
            raise WorkbookError(f"{where}: line {start + 1}: ```{info}: expected one of "
                                f"{', '.join(f'{lang} {t}' for lang in LANGUAGES for t in TIERS)}")
        output = text = None
        if n + 1 < len(fences):
            o_start, o_end, o_info = fences[n + 1]
            if o_info == "text" and all(not line.strip() for line in lines[end + 1:o_start]):
                output, text = (o_start, o_end), "\n".join(lines[o_start + 1:o_end])
        source = "\n".join(lines[start + 1:end])
        if words[0] == "sh":
            for line in source.splitlines():
                if line.strip() and not line.startswith("beliefbot "):
                    raise WorkbookError(f"{where}: line {start + 1}: {line!r}: an sh block holds "
                                        "beliefbot commands only, one a line")
        blocks.append(Block(words[0], words[1], source, start, end, output, text))
    return lines, blocks


def run_block(block: Block, cli: Callable[[list[str]], int]) -> str:
    """Run ``block`` in the current folder and return what it printed (no trailing newline)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        if block.language == "python":
            try:
                exec(compile(block.source, f"<workbook block at line {block.start + 1}>", "exec"),
                     {"__name__": "__workbook__"})
            except Exception as exc:  # the block's own code: report where, whatever it raised
                raise WorkbookError(f"line {block.start + 1}: the python block raised "
                                    f"{type(exc).__name__}: {exc}") from exc
        else:
            several = len(block.commands) > 1
            for k, line in enumerate(block.commands):
                if several:
                    print(("\n" if k else "") + "$ " + line)
                status = cli(shlex.split(line)[1:])
                if status:
                    raise WorkbookError(f"line {block.start + 1}: `{line}` exited with status {status}")
    return out.getvalue().rstrip("\n")


def _cli(argv: list[str]) -> int:
    from beliefbot.tools.cli import main
    try:
        return main(argv)
    except SystemExit as exc:  # argparse refusing a command line
        return int(exc.code or 0)


@contextlib.contextmanager
def _in_folder(path: Path):
    before = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


def project_folder(workbook: Path) -> Path:
    """The folder the workbook's commands run in: the parent of the folder holding it (docs/)."""
    return workbook.resolve().parent.parent


@dataclass(frozen=True)
class Report:
    """What a regeneration did: blocks run and seconds taken, per tier."""

    blocks: dict[str, int]
    seconds: dict[str, float]


def regenerate(path: str | Path, *, tiers: Sequence[str] = TIERS, cli: Callable[[list[str]], int] = _cli,
               progress: Callable[[Block, float], None] | None = None) -> Report:
    """Run every block of ``tiers`` in the workbook at ``path`` and rewrite their outputs in place.

    Slow outputs get a stamp line; a block that fails stops everything before the file is
    rewritten, so the committed workbook is never half regenerated.
    """
    path = Path(path)
    try:
        markdown = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WorkbookError(f"{path}: cannot read ({exc.strerror})") from None
    lines, blocks = parse(markdown, str(path))
    root = project_folder(path)
    outputs: dict[int, str] = {}
    report = Report({t: 0 for t in tiers}, {t: 0.0 for t in tiers})
    with _in_folder(root):
        if "slow" in tiers:
            shutil.rmtree(RUNS_DIR, ignore_errors=True)
            RUNS_DIR.mkdir(parents=True)
        for n, block in enumerate(blocks):
            if block.tier not in tiers:
                continue
            t0 = time.perf_counter()
            text = run_block(block, cli)
            seconds = time.perf_counter() - t0
            if block.tier == "slow":
                day = datetime.now(timezone.utc).date().isoformat()
                text += f"\n[slow tier: made by `{REGENERATE}` on {day} in {seconds:.0f} s]"
            outputs[n] = text
            report.blocks[block.tier] += 1
            report.seconds[block.tier] += seconds
            if progress:
                progress(block, seconds)
    write_text_atomic(path, _rewrite(lines, blocks, outputs))
    return report


def _rewrite(lines: list[str], blocks: list[Block], outputs: dict[int, str]) -> str:
    out: list[str] = []
    k = 0
    for n, block in enumerate(blocks):
        if n not in outputs:
            continue
        if block.output is None:
            out += lines[k:block.end + 1] + ["", "```text", outputs[n], "```"]
            k = block.end + 1
        else:
            out += lines[k:block.output[0] + 1] + [outputs[n]]
            k = block.output[1]
    return "\n".join(out + lines[k:])


def stale_blocks(path: str | Path, *, cli: Callable[[list[str]], int] = _cli) -> list[tuple[Block, str]]:
    """Re-run the fast blocks of the workbook at ``path``; return each block whose output differs,
    with what it prints now.

    They run in a scratch copy of the workbook's folder (docs/ and its pictures), so checking
    writes nothing into the project; a fast block may read only that folder and built-in data.
    """
    path = Path(path)
    _, blocks = parse(path.read_text(encoding="utf-8"), str(path))
    stale = []
    with tempfile.TemporaryDirectory(prefix="beliefbot-workbook-") as scratch:
        folder = Path(scratch) / path.resolve().parent.name
        shutil.copytree(path.resolve().parent, folder)
        with _in_folder(Path(scratch)):
            for block in blocks:
                if block.tier == "fast":
                    now = run_block(block, cli)
                    if block.text != now:
                        stale.append((block, now))
    return stale


def format_problems(path: str | Path, parser_check: Callable[[list[str]], None] | None = None) -> list[str]:
    """What is wrong with the workbook's form, without running anything: blocks without output,
    slow outputs without their stamp, pictures it shows that are missing, "By hand:" numbers
    that the next output does not print, and (with ``parser_check``) sh commands it refuses."""
    path = Path(path)
    markdown = path.read_text(encoding="utf-8")
    lines, blocks = parse(markdown, str(path))
    problems = []
    for block in blocks:
        where = f"line {block.start + 1}"
        if not block.text or not block.text.strip():
            problems.append(f"{where}: {block.tier} block has no output")
        elif block.tier == "slow":
            last = block.text.splitlines()[-1]
            if not STAMP.match(last) or len(block.text.splitlines()) < 2:
                problems.append(f"{where}: slow output does not end with its stamp line: {last!r}")
        if parser_check and block.language == "sh":
            for line in block.commands:
                try:
                    parser_check(shlex.split(line)[1:])
                except SystemExit:
                    problems.append(f"{where}: `{line}` is not a valid command line now")
    for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", markdown):
        if not (path.parent / target).is_file():
            problems.append(f"picture {target} is missing")
    problems += _hand_mismatches(lines, blocks)
    return problems


def _hand_mismatches(lines: list[str], blocks: Iterable[Block]) -> list[str]:
    """Every number on a "By hand: ..." line must appear in the output of the next runnable block."""
    blocks = list(blocks)
    problems = []
    for k, line in enumerate(lines):
        m = _HAND.match(line)
        if not m:
            continue
        after = next((b for b in blocks if b.start > k), None)
        if after is None or after.text is None:
            problems.append(f"line {k + 1}: 'By hand:' line without a program output after it")
            continue
        printed = set(_NUMBER.findall(after.text))
        missing = [x for x in _NUMBER.findall(m.group("numbers")) if x not in printed]
        if missing:
            problems.append(f"line {k + 1}: by hand {', '.join(missing)}, which the program's output "
                            f"at line {after.start + 1} does not print")
    return problems
