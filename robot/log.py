"""Run logs as JSON Lines: a header line, then one line per step, flushed as they happen.

A run cut off at any point reads back up to its last whole line. No pickle, ever.

Version 2 adds lines of other kinds, which say it: ``"kind": "gap"``, a lost link the run
survived, written just before the line of the step it happened in; ``"kind": "kidnap"``, the
simulated robot moved by hand or by script, written between the steps it came between.
Version 1 logs (steps only) still read.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beliefbot.maps import Pose, RobotGeometry
from beliefbot.maps.errors import MapError
from beliefbot.maps.files import OutputError

from .errors import LogError

FORMAT = "beliefbot-log"
VERSION = 2
#: the versions read_log reads
READ_VERSIONS = (1, 2)
_HEADER_FIELDS = ("robot", "map", "geometry", "step_duration_s", "seed")
_STEP_FIELDS = ("t", "command", "odometry", "sonar", "stalled", "true_pose")
_GAP_FIELDS = ("step", "t", "duration_s", "reason", "odometry_before", "odometry_after", "max_motion",
               "attempts")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LogHeader:
    """What a run was: which robot (its URL), which map, its geometry, step length, seed."""

    robot: str
    map_name: str
    map_hash: str
    geometry: RobotGeometry
    step_duration_s: float
    seed: int | None = None
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "robot": self.robot,
                "map": {"name": self.map_name, "hash": self.map_hash},
                "geometry": self.geometry.to_dict(), "step_duration_s": self.step_duration_s,
                "seed": self.seed, **self.extra}


@dataclass(frozen=True)
class StepRecord:
    """One fixed-time step: the command and the resting state after it.

    t [s] on the robot's clock; command (forward m/s, rotate rad/s); sonar ndarray shape
    (n_sonars,), float64 metres; true_pose None where the truth is unknown.
    """

    t: float
    command: tuple[float, float]
    odometry: Pose
    sonar: np.ndarray
    stalled: bool
    true_pose: Pose | None

    def to_json(self) -> dict:
        return {"t": self.t, "command": [float(c) for c in self.command],
                "odometry": self.odometry.to_list(), "sonar": [float(r) for r in self.sonar],
                "stalled": bool(self.stalled),
                "true_pose": None if self.true_pose is None else self.true_pose.to_list()}


@dataclass(frozen=True)
class GapRecord:
    """A lost link that the run survived by reopening the robot.

    step: the steps completed before the gap (it happened during step ``step``, counted from
    0, which then ended with a settle step on the reopened robot). t [s]: when the link was
    found lost, on the run's clock. duration_s [s]: from the end of the last good step to the
    reopened robot's first state. reason: the error that said the link was lost.
    odometry_before: the last pose in the old odometry frame; odometry_after: the first in the
    new one (the same frame continued on a cable, a fresh (0, 0, 0) on a new TCP session).
    max_motion: (forward [m], turn [rad]), signed: the most the robot can have moved unseen
    (its last command held until it was stopped); the motion in the gap is taken to lie
    between none and that. attempts: the reconnection attempts it took.
    """

    step: int
    t: float
    duration_s: float
    reason: str
    odometry_before: Pose
    odometry_after: Pose
    max_motion: tuple[float, float]
    attempts: int

    def to_json(self) -> dict:
        return {"kind": "gap", "step": self.step, "t": self.t, "duration_s": self.duration_s,
                "reason": self.reason, "odometry_before": self.odometry_before.to_list(),
                "odometry_after": self.odometry_after.to_list(),
                "max_motion": [float(m) for m in self.max_motion], "attempts": self.attempts}


@dataclass(frozen=True)
class KidnapRecord:
    """The simulated robot picked up and put down at ``to`` (a Pose in the map frame) after
    ``step`` steps (before step number ``step``, counted from 0)."""

    step: int
    to: Pose

    def to_json(self) -> dict:
        return {"kind": "kidnap", "step": self.step, "to": self.to.to_list()}


@dataclass(frozen=True)
class RunLog:
    """A log read back: its header, its whole steps, its gaps and kidnaps (in order), and
    whether the last line was cut off."""

    path: Path
    header: LogHeader
    steps: list[StepRecord]
    truncated: bool = False
    gaps: list[GapRecord] = field(default_factory=list)
    kidnaps: list[KidnapRecord] = field(default_factory=list)


class LogWriter:
    """Writes a run log; every line is flushed when written."""

    def __init__(self, path: str | Path, header: LogHeader):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write the run log ({exc.strerror})") from None
        self._write(header.to_json())

    def _write(self, obj: dict) -> None:
        self._file.write(json.dumps(obj, allow_nan=False) + "\n")
        self._file.flush()

    def write_step(self, record: StepRecord) -> None:
        self._write(record.to_json())

    def write_gap(self, record: GapRecord) -> None:
        self._write(record.to_json())

    def write_kidnap(self, record: KidnapRecord) -> None:
        self._write(record.to_json())

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _pose(value, where: str) -> Pose:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
        raise LogError(f"{where}: expected [x, y, theta] numbers, got {value!r}")
    return Pose(*value)


def _parse_header(obj, path: Path) -> LogHeader:
    if not isinstance(obj, dict) or "format" not in obj:
        raise LogError(f"{path}: not a beliefbot log (line 1 has no 'format')")
    if obj["format"] != FORMAT:
        raise LogError(f"{path}: format {obj['format']!r} is not a {FORMAT!r}")
    if obj.get("version") not in READ_VERSIONS:
        raise LogError(f"{path}: log version {obj.get('version')!r} is not supported; expected one of "
                       f"{', '.join(map(str, READ_VERSIONS))}")
    for key in _HEADER_FIELDS:
        if key not in obj:
            raise LogError(f"{path}: line 1: missing header field '{key}'")
    m = obj["map"]
    if not isinstance(m, dict) or not isinstance(m.get("name"), str) or not isinstance(m.get("hash"), str):
        raise LogError(f"{path}: line 1: field 'map': expected {{\"name\": ..., \"hash\": ...}}, got {m!r}")
    try:
        geometry = RobotGeometry.from_dict(obj["geometry"], source=f"{path}: line 1: field 'geometry'")
    except MapError as exc:
        raise LogError(str(exc)) from None
    duration = obj["step_duration_s"]
    if not isinstance(duration, (int, float)) or not duration > 0:
        raise LogError(f"{path}: line 1: field 'step_duration_s': expected a positive number, got {duration!r}")
    seed = obj["seed"]
    if seed is not None and not isinstance(seed, int):
        raise LogError(f"{path}: line 1: field 'seed': expected an integer or null, got {seed!r}")
    extra = {k: v for k, v in obj.items() if k not in (*_HEADER_FIELDS, "format", "version")}
    return LogHeader(robot=str(obj["robot"]), map_name=m["name"], map_hash=m["hash"], geometry=geometry,
                     step_duration_s=float(duration), seed=seed, extra=extra)


def _parse_step(obj, n_sonars: int, where: str) -> StepRecord:
    if not isinstance(obj, dict):
        raise LogError(f"{where}: expected a step object")
    for key in _STEP_FIELDS:
        if key not in obj:
            raise LogError(f"{where}: missing field '{key}'")
    command = obj["command"]
    if not isinstance(command, list) or len(command) != 2 or not all(isinstance(c, (int, float)) for c in command):
        raise LogError(f"{where}: field 'command': expected [forward, rotate], got {command!r}")
    sonar = obj["sonar"]
    if (not isinstance(sonar, list) or len(sonar) != n_sonars
            or not all(isinstance(r, (int, float)) and math.isfinite(r) for r in sonar)):
        raise LogError(f"{where}: field 'sonar': expected {n_sonars} ranges in metres, got {sonar!r}")
    if not isinstance(obj["t"], (int, float)):
        raise LogError(f"{where}: field 't': expected seconds, got {obj['t']!r}")
    true_pose = None if obj["true_pose"] is None else _pose(obj["true_pose"], f"{where}: field 'true_pose'")
    return StepRecord(t=float(obj["t"]), command=(float(command[0]), float(command[1])),
                      odometry=_pose(obj["odometry"], f"{where}: field 'odometry'"),
                      sonar=np.array(sonar, dtype=np.float64), stalled=bool(obj["stalled"]),
                      true_pose=true_pose)


def _parse_gap(obj: dict, steps_before: int, where: str) -> GapRecord:
    for key in _GAP_FIELDS:
        if key not in obj:
            raise LogError(f"{where}: gap: missing field '{key}'")
    if obj["step"] != steps_before:
        raise LogError(f"{where}: gap: field 'step' is {obj['step']!r}, but {steps_before} steps come before it")
    for key in ("t", "duration_s"):
        value = obj[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise LogError(f"{where}: gap: field '{key}': expected seconds >= 0, got {value!r}")
    motion = obj["max_motion"]
    if (not isinstance(motion, list) or len(motion) != 2
            or not all(isinstance(m, (int, float)) and math.isfinite(m) for m in motion)):
        raise LogError(f"{where}: gap: field 'max_motion': expected [forward_m, turn_rad], got {motion!r}")
    attempts = obj["attempts"]
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise LogError(f"{where}: gap: field 'attempts': expected a positive integer, got {attempts!r}")
    return GapRecord(step=steps_before, t=float(obj["t"]), duration_s=float(obj["duration_s"]),
                     reason=str(obj["reason"]),
                     odometry_before=_pose(obj["odometry_before"], f"{where}: gap: field 'odometry_before'"),
                     odometry_after=_pose(obj["odometry_after"], f"{where}: gap: field 'odometry_after'"),
                     max_motion=(float(motion[0]), float(motion[1])), attempts=attempts)


def _parse_kidnap(obj: dict, steps_before: int, where: str) -> KidnapRecord:
    for key in ("step", "to"):
        if key not in obj:
            raise LogError(f"{where}: kidnap: missing field '{key}'")
    if obj["step"] != steps_before:
        raise LogError(f"{where}: kidnap: field 'step' is {obj['step']!r}, but {steps_before} steps come before it")
    return KidnapRecord(step=steps_before, to=_pose(obj["to"], f"{where}: kidnap: field 'to'"))


def read_log(path: str | Path) -> RunLog:
    """Read and validate a run log. A cut-off last line is reported and dropped."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: cannot read log ({exc})") from None
    lines = text.split("\n")
    ends_cleanly = lines[-1] == ""
    if ends_cleanly:
        lines.pop()
    if not lines:
        raise LogError(f"{path}: empty file; expected a {FORMAT} header line")
    try:
        header = _parse_header(json.loads(lines[0]), path)
    except json.JSONDecodeError:
        raise LogError(f"{path}: not a beliefbot log (line 1 is not JSON)") from None
    steps: list[StepRecord] = []
    gaps: list[GapRecord] = []
    kidnaps: list[KidnapRecord] = []
    truncated = False
    for number, line in enumerate(lines[1:], start=2):
        last = number == len(lines)
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            if last and not ends_cleanly:
                truncated = True
                log.warning("%s: line %d is cut off; read the %d whole steps before it", path, number, len(steps))
                break
            raise LogError(f"{path}: line {number} is not JSON") from None
        kind = obj.get("kind", "step") if isinstance(obj, dict) else "step"
        if kind == "step":
            steps.append(_parse_step(obj, header.geometry.n_sonars, f"{path}: line {number}"))
        elif kind == "gap":
            gaps.append(_parse_gap(obj, len(steps), f"{path}: line {number}"))
        elif kind == "kidnap":
            kidnaps.append(_parse_kidnap(obj, len(steps), f"{path}: line {number}"))
        else:   # a kind from a later version: what this reader knows still reads
            log.warning("%s: line %d is of kind %r, which this version does not know; skipped",
                        path, number, kind)
    return RunLog(path=path, header=header, steps=steps, truncated=truncated, gaps=gaps, kidnaps=kidnaps)
