"""A sweep's stored results: one record per run, and the folder that holds them.

A folder of results (``SweepFolder``) holds sweep.json (the sweep as run), runs/RUN.json (one
record per run, written whole when the run ends), timings.jsonl (wall times and hosts: never
in a record, so that records are the same bit for bit on any engine and any number of
workers; with each run's filter update time, replayed over its own data once it is over),
runs.csv, summary.md, index.html (the same as a page), plots/, and on request logs/RUN/ (each
run's log.jsonl, metrics.json and report.html, for ``beliefbot replay``).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from beliefbot.maps.files import OutputError, write_text_atomic

from .scoring import RunSummary
from .sweep_file import RECORD_VERSION, Job, Sweep, SweepError

RECORD_FORMAT = "beliefbot-sweep-record"


@dataclass(frozen=True)
class Record:
    """One run's stored result: its config, summary and per-update trace, or its error."""

    run_id: str
    condition: str
    condition_index: int
    seed: int
    #: the condition's fields as the sweep file gives them
    config: dict
    #: every setting of the run (run_settings), {} when it could not be made
    settings: dict
    #: "ok" or "failed"
    status: str
    error: str | None
    summary: RunSummary | None
    #: per update, metrics.json's entry (update, step, best_pose, true_pose, degenerate, error_m,
    #: error_rad, expected_distance_m, mass_near_truth, normalized_entropy)
    trace: tuple[dict, ...]

    def to_json(self) -> str:
        body = {"format": RECORD_FORMAT, "version": RECORD_VERSION, "run": self.run_id,
                "condition": self.condition, "condition_index": self.condition_index, "seed": self.seed,
                "config": self.config, "settings": self.settings, "status": self.status, "error": self.error,
                "summary": None if self.summary is None else self.summary.to_dict(),
                "trace": list(self.trace)}
        return json.dumps(body) + "\n"

    @classmethod
    def from_json(cls, text: str, source: str) -> Record:
        try:
            body = json.loads(text)
            if body.get("format") != RECORD_FORMAT or body.get("version") != RECORD_VERSION:
                raise ValueError(f"expected format {RECORD_FORMAT} version {RECORD_VERSION}")
            summary = None if body["summary"] is None else RunSummary(**body["summary"])
            return cls(body["run"], body["condition"], body["condition_index"], body["seed"], body["config"],
                       body["settings"], body["status"], body["error"], summary, tuple(body["trace"]))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise SweepError(f"{source}: not a sweep record ({exc})") from None

    @classmethod
    def failed(cls, job: Job, error: str, settings: dict | None = None) -> Record:
        return cls(job.run_id, job.condition, job.condition_index, job.seed, job.fields, settings or {}, "failed",
                   error, None, ())



class SweepFolder:
    """A sweep's results on disk (see the module's docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.runs = self.path / "runs"

    def open(self, sweep: Sweep, *, restart: bool = False) -> None:
        """Make the folder for ``sweep``, or take up an existing one of the same sweep. A folder
        of another sweep is refused unless ``restart``, which removes what it holds first."""
        marker = self.path / "sweep.json"
        if self.path.exists() and not self.path.is_dir():
            raise SweepError(f"--out {self.path}: exists and is not a folder")
        if self.path.is_dir() and any(self.path.iterdir()) and not marker.exists():
            raise SweepError(f"--out {self.path}: not empty and not a sweep's folder (no sweep.json); "
                             "choose another")
        if marker.exists():
            held = self._held(marker)
            if held.get("digest") != sweep.digest() and not restart:
                raise SweepError(f"--out {self.path}: holds the results of another sweep "
                                 f"({self._difference(held, sweep)}); give --restart to discard them "
                                 "and start over, or choose another folder")
            if restart:
                self._clear()
        try:
            self.runs.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepError(f"--out {self.path}: cannot create the folder ({exc.strerror})") from None
        write_text_atomic(marker, json.dumps({**sweep.to_dict(), "digest": sweep.digest()}, indent=1) + "\n")

    @staticmethod
    def _held(marker: Path) -> dict:
        try:
            return json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return {}

    @staticmethod
    def _difference(held: dict, sweep: Sweep) -> str:
        new = sweep.to_dict()
        for key in ("name", "seeds", "report"):
            if held.get(key) != new[key]:
                return f"its {key} was {held.get(key)!r}, now {new[key]!r}"
        old_c, new_c = held.get("conditions") or [], new["conditions"]
        if len(old_c) != len(new_c):
            return f"it had {len(old_c)} conditions, now {len(new_c)}"
        for a, b in zip(old_c, new_c):
            if a != b:
                return f"condition {b['label']!r} changed"
        return "sweep.json differs"

    def _clear(self) -> None:
        shutil.rmtree(self.path / "logs", ignore_errors=True)
        for path in [*self.runs.glob("*.json"), *self.runs.glob(".*.part"), *(self.path / "plots").glob("*.png"),
                     *(self.path / name for name in ("timings.jsonl", "runs.csv", "summary.md", "index.html"))]:
            path.unlink(missing_ok=True)

    def records(self) -> dict[str, Record]:
        """The records written so far, by run id (an unreadable one counts as missing)."""
        for stale in self.runs.glob(".*.part"):  # a write cut off by a kill
            stale.unlink(missing_ok=True)
        found = {}
        for path in sorted(self.runs.glob("*.json")):
            try:
                record = Record.from_json(path.read_text(encoding="utf-8"), str(path))
            except (OSError, UnicodeDecodeError, SweepError):
                continue
            if record.run_id == path.stem:
                found[record.run_id] = record
        return found

    def write_record(self, run_id_: str, text: str) -> None:
        write_text_atomic(self.runs / f"{run_id_}.json", text)

    def log_timing(self, entry: dict) -> None:
        """Append one line to timings.jsonl (flushed, so a killed sweep keeps what it timed)."""
        try:
            with open(self.path / "timings.jsonl", "a", encoding="utf-8") as f:
                f.write(json.dumps(entry) + "\n")
        except OSError as exc:
            raise OutputError(f"{self.path / 'timings.jsonl'}: cannot write ({exc.strerror})") from None

    def timings(self) -> list[dict]:
        path = self.path / "timings.jsonl"
        if not path.exists():
            return []
        out = []
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut off by a kill
                continue
        return out
