"""A sweep file: its schema, its checks, and the runs its conditions stand for.

A sweep file is TOML. Every key of a condition is a plain run field (below); the file says
which fields every run shares, which to cross, and over which seeds::

    name = "resolution"            # optional, default: the file's stem
    description = "..."            # optional, for the summary
    note = "..."                   # optional, printed under the table
    report = "conditions"          # or "trace": the per-update means of a single condition
    label = "grid {grid}"          # optional: a condition's name, str.format over its fields
    seeds = 10                     # seeds 0..9; or a list of seeds, [0, 4, 7]

    [base]                         # fields every run shares (unset: beliefbot run's defaults)
    steps = 500

    [cross]                        # field = [values]: one condition per combination
    grid = [10, 20, 30]

    [[conditions]]                 # and/or conditions written out, each with its fields and
    label = "stay"                 # an optional label; crossed with [cross] when both are given
    behavior = "stay"

Conditions come in file order, [cross] keys varying last key fastest. A condition's fields are
[base], then its [[conditions]] table, then its [cross] values; its label is its table's own
(followed by its crossed values), else the top-level template, else its crossed values.

Run fields: ``world`` (a built-in world or a map file), ``grid`` (K or [nx, ny, ntheta]),
``sensor`` ("lab", "gauss", "beam", "calibrated", a model file, or an inline table such as {model = "gauss",
sigma_m = 0.25}), ``sonar`` (a simulator sonar preset by name, passed as the sim: URL's
``sonar=NAME``, or a table of SonarModel knobs, passed as ``sonar_KNOB=VALUE``), ``robot_type``
(a robot type: RunConfig's ``robot_type`` where it has one, else the sim: URL's ``robot=``),
``sim`` (a table of any other sim: URL knobs), ``motion`` (a table of MotionModel fields),
``update_every``, ``steps``, ``kidnap_at`` (a step, "auto", or false for never), ``start``
("random" or "map"), ``behavior`` ("wander" or "stay"), and any other field of
behaviors.runs.RunConfig (a filter kind, its size...) passed to it as written. Relative paths
are read from the sweep file's folder.

A condition with ``log`` (the path of a run log, ``{seed}`` standing for the seed, e.g. one that
``--keep-logs`` kept) replays that log instead of simulating, as ``beliefbot replay`` does,
with the ``grid``, ``sensor``, ``motion`` and ``update_every`` it gives (the log's own where it
gives none); it takes no other field. Its table then comes from the logs, not from a new
simulation.

The same seed in the same world with the same ring and robot gives the same robot path and
readings whatever the filter settings (the behavior and the kidnapping never look at the
estimate), so conditions that differ only in filter settings compare on the same data.

sweep.json, the folder's record of the sweep as run, is ``Sweep.to_dict()`` and its digest;
the records and their folder are in records.py, running a sweep in sweep.py.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from urllib.parse import urlencode

from beliefbot.localization import MotionModel
from beliefbot.localization.sensor import NAMED_MODELS, sensor_model_from_dict, sensor_model_from_spec
from beliefbot.maps import BeliefbotError, builtin_worlds
from beliefbot.robot import open_robot

from .runs import BEHAVIORS, STARTS, ReplaySettings, RunConfig, RunPlan, plan

#: sweep.json's format, and the version of sweep.json and of the records (records.py)
FOLDER_FORMAT = "beliefbot-sweep"
RECORD_VERSION = 1
REPORTS = ("conditions", "trace")

_TOP_KEYS = ("name", "description", "note", "report", "label", "seeds", "base", "cross", "conditions")
#: fields a sweep converts itself; every other RunConfig field is passed through as written
_OWN_FIELDS = ("world", "grid", "sensor", "sonar", "robot_type", "sim", "motion", "update_every", "steps",
               "kidnap_at", "start", "behavior", "log")
#: the fields a replay of a log takes (the rest of a run comes from the log)
_REPLAY_FIELDS = ("log", "grid", "sensor", "motion", "update_every")
#: RunConfig fields a sweep does not take, and why
_REFUSED = {"robot": "name the world, sonar, robot_type and sim knobs instead",
            "seed": "seeds are the sweep's top-level 'seeds'",
            "video": "a sweep writes no videos", "fps": "a sweep writes no videos",
            "progress": "a sweep shows one progress bar of its own"}
_RUN_FIELDS = {f.name for f in fields(RunConfig)}


class SweepError(BeliefbotError):
    """A sweep file that cannot be run, or a results folder that does not fit it."""


# -- the sweep file -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Condition:
    """One crossed combination: its label and its fields (JSON-ready, grid as [nx, ny, ntheta])."""

    index: int
    label: str
    fields: dict


@dataclass(frozen=True)
class Job:
    """One run of a sweep: small and plain, so it crosses process and network boundaries."""

    run_id: str
    condition: str
    condition_index: int
    seed: int
    fields: dict
    #: the sweep file's folder, for relative map and model paths
    base_dir: str
    #: where the run writes its log.jsonl and metrics.json (None: nowhere)
    log_dir: str | None = None

    def config(self) -> RunConfig:
        return run_config(self.fields, self.seed, Path(self.base_dir))


@dataclass(frozen=True)
class Sweep:
    name: str
    description: str
    note: str
    report: str
    seeds: tuple[int, ...]
    conditions: tuple[Condition, ...]
    base_dir: str
    #: where the sweep came from, for messages
    source: str

    def jobs(self) -> list[Job]:
        """Every run, condition by condition, seed by seed."""
        return [Job(run_id(c.index, s), c.label, c.index, s, c.fields, self.base_dir)
                for c in self.conditions for s in self.seeds]

    def to_dict(self) -> dict:
        """What decides the records (not where the file was): a folder's sweep.json. Each
        condition's settings hold the defaults too, so a folder made before a default changed
        is not resumed as if nothing had."""
        def settings(c: Condition) -> dict | str:
            try:
                if "log" in c.fields:
                    return replay_settings(replay_plan(c.fields, self.seeds[0], Path(self.base_dir))[1], c.fields)
                return run_settings(run_config(c.fields, 0, Path(self.base_dir)), c.fields)
            except BeliefbotError as exc:  # its runs will fail with this error; it is part of the sweep too
                return str(exc)

        return {"format": FOLDER_FORMAT, "version": RECORD_VERSION, "name": self.name, "report": self.report,
                "seeds": list(self.seeds),
                "conditions": [{"label": c.label, "fields": c.fields, "settings": settings(c)}
                               for c in self.conditions]}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def with_overrides(self, *, seeds: Sequence[int] | None = None, steps: int | None = None) -> Sweep:
        """The same sweep over other seeds, or with every run's steps set to ``steps``."""
        conditions = self.conditions
        if steps is not None:
            conditions = tuple(Condition(c.index, c.label, {**c.fields, "steps": int(steps)}) for c in conditions)
        return Sweep(self.name, self.description, self.note, self.report,
                     self.seeds if seeds is None else tuple(int(s) for s in seeds), conditions,
                     self.base_dir, self.source)


def run_id(condition_index: int, seed: int) -> str:
    return f"c{condition_index:03d}-s{seed:04d}"


def builtin_sweeps() -> list[str]:
    """The names of the sweep files shipped in behaviors/sweeps/."""
    folder = resources.files("beliefbot.behaviors") / "sweeps"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_sweep(name: str) -> Sweep:
    folder = resources.files("beliefbot.behaviors") / "sweeps"
    if name not in builtin_sweeps():
        raise SweepError(f"no built-in sweep {name!r}; expected one of {', '.join(builtin_sweeps())}")
    path = folder / f"{name}.toml"
    return parse_sweep(path.read_text(encoding="utf-8"), source=f"built-in sweep {name}",
                       default_name=name, base_dir=str(folder))


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; SweepError names the file, the key and what was expected."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except OSError as exc:
        raise SweepError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise SweepError(f"{path}: not a sweep file (not UTF-8 text); expected TOML") from None
    return parse_sweep(text, source=str(path), default_name=path.stem, base_dir=str(path.resolve().parent))


def parse_sweep(text: str, *, source: str, default_name: str, base_dir: str) -> Sweep:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source}: not TOML ({exc})") from None
    for key in data:
        if key not in _TOP_KEYS:
            raise SweepError(f"{source}: unknown key '{key}'; expected some of {', '.join(_TOP_KEYS)}")
    texts = {}
    for key in ("name", "description", "note", "report", "label"):
        if key in data and not isinstance(data[key], str):
            raise SweepError(f"{source}: key '{key}': expected a string, got {data[key]!r}")
        texts[key] = data.get(key)
    report = texts["report"] or "conditions"
    if report not in REPORTS:
        raise SweepError(f"{source}: key 'report': expected one of {', '.join(REPORTS)}, got {report!r}")
    seeds = _seeds(data.get("seeds", 10), source)
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise SweepError(f"{source}: key 'base': expected a table of run fields")
    _check_fields(base, f"{source}: [base]")
    cross = data.get("cross", {})
    if not isinstance(cross, dict):
        raise SweepError(f"{source}: key 'cross': expected a table of field = [values]")
    for key, values in cross.items():
        if not (isinstance(values, list) and values):
            raise SweepError(f"{source}: [cross] key '{key}': expected a non-empty list of values")
        for v in values:
            _check_fields({key: v}, f"{source}: [cross]")
    written = data.get("conditions", [{}])
    if not (isinstance(written, list) and written and all(isinstance(c, dict) for c in written)):
        raise SweepError(f"{source}: key 'conditions': expected [[conditions]] tables of run fields")
    conditions = []
    for n, cond in enumerate(written, 1):
        where = f"{source}: [[conditions]] {n}"
        own = {k: v for k, v in cond.items() if k != "label"}
        if "label" in cond and not isinstance(cond["label"], str):
            raise SweepError(f"{where}: key 'label': expected a string, got {cond['label']!r}")
        _check_fields(own, where)
        for key in own:
            if key in cross:
                raise SweepError(f"{where}: key '{key}' is crossed in [cross] too; set it in one place")
        for combo in itertools.product(*cross.values()):
            crossed = dict(zip(cross, combo))
            raw = {**base, **own, **crossed}
            if "log" in raw:
                extra = [k for k in raw if k not in _REPLAY_FIELDS]
                if extra:
                    raise SweepError(f"{where}: key '{extra[0]}' does not go with 'log': a replay takes its "
                                     f"world, robot, path and steps from the log; it takes "
                                     f"{', '.join(_REPLAY_FIELDS[1:])}")
            label = cond.get("label") or _label(texts["label"], raw, crossed, where)
            if cond.get("label") and crossed:
                label = f"{label} {_auto_label(crossed)}"
            conditions.append(Condition(len(conditions), label or texts["name"] or default_name,
                                        _normalized(raw)))
    seen: dict[str, int] = {}
    for c in conditions:
        if c.label in seen:
            raise SweepError(f"{source}: conditions {seen[c.label] + 1} and {c.index + 1} are both labelled "
                             f"{c.label!r}; give each a label of its own")
        seen[c.label] = c.index
    sweep = Sweep(texts["name"] or default_name, texts["description"] or "", texts["note"] or "", report,
                  seeds, tuple(conditions), base_dir, source)
    if report == "trace" and len(conditions) != 1:
        raise SweepError(f"{source}: key 'report': \"trace\" reports one condition; this sweep has "
                         f"{len(conditions)}")
    return sweep


def _seeds(value, source: str) -> tuple[int, ...]:
    def is_seed(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0

    if is_seed(value) and value >= 1:
        return tuple(range(value))
    if isinstance(value, list) and value and all(is_seed(v) for v in value) and len(set(value)) == len(value):
        return tuple(value)
    raise SweepError(f"{source}: key 'seeds': expected a count N >= 1 (seeds 0..N-1) or a list of distinct "
                     f"integers >= 0, got {value!r}")


def _check_fields(values: dict, where: str) -> None:
    """Check each run field's type (values are checked further by plan() when the sweep is checked)."""
    for key, v in values.items():
        if key in _REFUSED:
            raise SweepError(f"{where}: key '{key}' is not a sweep field: {_REFUSED[key]}")
        if key not in _OWN_FIELDS and key not in _RUN_FIELDS:
            valid = sorted(set(_OWN_FIELDS) | _RUN_FIELDS - set(_REFUSED))
            raise SweepError(f"{where}: unknown key '{key}'; expected some of {', '.join(valid)}")
        expected = _field_problem(key, v)
        if expected:
            raise SweepError(f"{where}: key '{key}': expected {expected}, got {v!r}")


def _is_int(v, least: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= least


def _is_scalar(v) -> bool:
    return isinstance(v, (str, int, float, bool))


def _field_problem(key: str, v) -> str | None:
    """What ``key`` expects, if ``v`` is not of that kind; None if it is."""
    if key in ("world", "robot_type"):
        return None if isinstance(v, str) and v else "a name"
    if key == "log":
        return None if isinstance(v, str) and v else "the path of a run log, {seed} standing for the seed"
    if key == "grid":
        ok = _is_int(v, 1) or (isinstance(v, list) and len(v) == 3 and all(_is_int(k, 1) for k in v))
        return None if ok else "K (a K x K x K grid) or [nx, ny, ntheta], positive integers"
    if key == "sensor":
        return None if isinstance(v, (str, dict)) else "a model name, a model file, or a table such as " \
                                                        "{model = \"gauss\", sigma_m = 0.5}"
    if key == "sonar":
        ok = isinstance(v, str) or (isinstance(v, dict) and all(_is_scalar(x) for x in v.values()))
        return None if ok else "a sonar preset's name or a table of sonar knobs"
    if key in ("sim", "motion"):
        ok = isinstance(v, dict) and all(_is_scalar(x) for x in v.values())
        return None if ok else "a table of name = value"
    if key in ("update_every", "steps"):
        return None if _is_int(v, 1) else "a positive integer"
    if key == "kidnap_at":
        return None if _is_int(v, 1) or v == "auto" or v is False else "a step >= 1, \"auto\" or false (never)"
    if key == "start":
        return None if v in STARTS else f"one of {', '.join(STARTS)}"
    if key == "behavior":
        return None if v in BEHAVIORS else f"one of {', '.join(BEHAVIORS)}"
    return None


def _normalized(raw: dict) -> dict:
    out = dict(raw)
    if isinstance(out.get("grid"), int):
        out["grid"] = [out["grid"]] * 3
    return out


def _auto_label(crossed: dict) -> str:
    def text(v) -> str:
        if isinstance(v, list):
            return "x".join(str(x) for x in v)
        if isinstance(v, dict):
            return " ".join(f"{k}={x}" for k, x in v.items())
        return str(v)

    return ", ".join(f"{k} {text(v)}" for k, v in crossed.items())


def _label(template: str | None, raw: dict, crossed: dict, where: str) -> str:
    if template is None:
        return _auto_label(crossed)
    try:
        return template.format(**raw)
    except (KeyError, IndexError) as exc:
        raise SweepError(f"{where}: key 'label': {template!r} names {exc}, which this condition does not "
                         "set") from None
    except (ValueError, TypeError) as exc:
        raise SweepError(f"{where}: key 'label': {template!r}: {exc}") from None


# -- from fields to a run -------------------------------------------------------------------------

def _beside(value: str, base_dir: Path) -> str:
    """A file named relative to the sweep file's folder, if there is one there; else as written
    (a built-in world's or a model's name)."""
    candidate = base_dir / value
    return str(candidate) if not Path(value).is_absolute() and candidate.is_file() else value


def _sensor_spec(value: str, base_dir: Path) -> str:
    """A sensor field: a named model (lab, gauss, beam, calibrated) as it is, else a model file."""
    return value if value in NAMED_MODELS else _beside(value, base_dir)


def _url_value(v) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    return repr(v) if isinstance(v, float) else str(v)


def robot_url(fields_: dict, base_dir: Path | None) -> str:
    """The sim: URL of a condition: its world, with its sonar preset or knobs, robot type and sim
    knobs; a map file relative to ``base_dir`` (None: the world as written)."""
    world = fields_.get("world", "tutorial")
    if base_dir is not None and (world not in builtin_worlds() or (base_dir / world).exists()):
        world = _beside(world, base_dir)
    query: dict[str, str] = {}

    def put(name: str, value, key: str) -> None:
        if name in query:
            raise SweepError(f"sim: URL knob '{name}' set twice (by '{key}' and another field)")
        query[name] = _url_value(value)

    sonar = fields_.get("sonar")
    if isinstance(sonar, str):
        put("sonar", sonar, "sonar")
    elif isinstance(sonar, dict):
        for k, v in sonar.items():
            put(f"sonar_{k}", v, "sonar")
    if "robot_type" in fields_ and "robot_type" not in _RUN_FIELDS:
        put("robot", fields_["robot_type"], "robot_type")
    for k, v in fields_.get("sim", {}).items():
        put(k, v, "sim")
    return f"sim:{world}" + (f"?{urlencode(query)}" if query else "")


def run_config(fields_: dict, seed: int, base_dir: Path) -> RunConfig:
    """The RunConfig of a condition's fields and a seed (no video, no progress bar of its own)."""
    kwargs: dict = {"robot": robot_url(fields_, base_dir), "seed": int(seed), "video": False, "progress": False}
    for key, v in fields_.items():
        if key in ("world", "sonar", "sim") or (key == "robot_type" and key not in _RUN_FIELDS):
            continue
        if key == "grid":
            kwargs["grid"] = tuple(v)
        elif key == "sensor":
            kwargs["sensor"] = (sensor_model_from_dict(v, source="key 'sensor'") if isinstance(v, dict)
                                else sensor_model_from_spec(_sensor_spec(v, base_dir)))
        elif key == "motion":
            kwargs["motion"] = MotionModel.from_dict(v, source="key 'motion'")
        elif key == "kidnap_at":
            kwargs["kidnap_at"] = None if v is False else v
        else:
            kwargs[key] = tuple(v) if isinstance(v, list) else v
    return RunConfig(**kwargs)


def replay_plan(fields_: dict, seed: int, base_dir: Path) -> tuple[Path, ReplaySettings]:
    """The log a replay condition names for ``seed``, and the filter settings it replays it with
    (those it does not set come from the log's header)."""
    try:
        name = fields_["log"].format(seed=seed)
    except (KeyError, IndexError, ValueError) as exc:
        raise SweepError(f"key 'log': {fields_['log']!r}: {exc!r}; only {{seed}} may be named") from None
    path = Path(name) if Path(name).is_absolute() else base_dir / name
    if not path.is_file():
        raise SweepError(f"key 'log': {path}: no such run log")
    sensor = fields_.get("sensor")
    if isinstance(sensor, dict):
        sensor = sensor_model_from_dict(sensor, source="key 'sensor'")
    elif sensor is not None:
        sensor = sensor_model_from_spec(_sensor_spec(sensor, base_dir))
    motion = fields_.get("motion")
    return path, ReplaySettings(grid=None if "grid" not in fields_ else tuple(fields_["grid"]),
                                update_every=fields_.get("update_every"), sensor=sensor,
                                motion=None if motion is None else MotionModel.from_dict(motion, source="key 'motion'"))


def replay_settings(settings: ReplaySettings, fields_: dict) -> dict:
    """A replay condition's settings as JSON: the log as the sweep names it, and the filter
    settings it gives (None: the log's own)."""
    return {"log": fields_["log"], "grid": _jsonable(settings.grid), "update_every": settings.update_every,
            "sensor": _jsonable(settings.sensor), "motion": _jsonable(settings.motion)}


#: RunConfig fields that do not change what a sweep's run computes (or are the job's own)
_NOT_SETTINGS = ("seed", "video", "video_format", "fps", "progress")


def _jsonable(value):
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value if isinstance(value, (str, int, float, bool, type(None))) else repr(value)


def run_settings(config: RunConfig | RunPlan, fields_: dict) -> dict:
    """Every setting of a run but its seed, as JSON, the defaults it did not set included (so a
    record says which sensor model it ran with even after a default changes); the world as the
    sweep file names it, so that the same sweep gives the same records wherever it is run. The
    defaults are those the run's plan resolves (its grid and sensor model for its map and ring)."""
    config = (config if isinstance(config, RunPlan) else plan(config)).config
    out = {f.name: _jsonable(getattr(config, f.name)) for f in fields(RunConfig) if f.name not in _NOT_SETTINGS}
    out["robot"] = robot_url(fields_, None)
    return out


def check_sweep(sweep: Sweep) -> None:
    """Check every condition as a run would (its map, models and options, its robot URL opened
    once) before anything runs; errors name the condition."""
    opened: set[str] = set()
    for c in sweep.conditions:
        try:
            if "log" in c.fields:
                for seed in sweep.seeds:
                    replay_plan(c.fields, seed, Path(sweep.base_dir))
                continue
            config = run_config(c.fields, sweep.seeds[0], Path(sweep.base_dir))
            plan(config)
            if config.robot not in opened:
                with open_robot(config.robot):
                    opened.add(config.robot)
        except BeliefbotError as exc:
            raise SweepError(f"{sweep.source}: condition {c.label!r}: {exc}") from None
