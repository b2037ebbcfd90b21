"""A localization run put together: robot, map, grid, table, filter, brain and its outputs.

``run()`` is what ``beliefbot run`` and the experiments do; ``replay()`` re-runs the filter
over a recorded log through the same brain loop, so a simulated run replays to the same
estimates. A run directory holds log.jsonl, belief.mp4 (H.264; belief.webm, VP9, on request:
one frame per update), metrics.json, belief.png (the last frame) and report.html with its
figures (behaviors/report.py).
"""

from __future__ import annotations

import logging
import math
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from beliefbot.localization import Filter, GridFilter, MotionModel, PoseGrid, SensorModel
from beliefbot.localization.grid import available_memory_bytes, default_shape, describe_grid, filter_bytes
from beliefbot.localization.mcl import MclConfig, ParticleFilter
from beliefbot.localization.sensor import sensor_model_from_dict, sensor_model_from_spec
from beliefbot.localization.video import FORMATS as VIDEO_FORMATS
from beliefbot.maps import (LAB_TYPE, PIONEER_3DX, BeliefbotError, Map, RobotType, builtin_worlds, load_map,
                            robot_type)
from beliefbot.robot import (GapRecord, LogError, ReconnectingRobot, ReconnectPolicy, RecordingRobot, ReplayError,
                             ReplayRobot, RunLog, open_robot, read_log, split_query, split_url)
from beliefbot.robot.p2os import type_for
from beliefbot.robot.pioneer import identify_serial_url

from .brain import Brain, Hook, Update
from .hooks import KidnapHook, MetricsHook, ProgressHook, VideoHook, learnt_record, run_summary, update_record
from .live import LiveHook
from .report import ReportFiles, read_run_dir, write_report
from .scoring import RunSummary
from .wander import AvoidAndWander, KeepOutRanges, Stay

log = logging.getLogger(__name__)

#: the lab's grid: 20 x 20 x 20
DEFAULT_GRID = (20, 20, 20)
DEFAULT_UPDATE_EVERY = 5
BEHAVIORS = ("wander", "stay")
STARTS = ("random", "map")
#: how tables and help name the sonar model of a run or replay told no other: ``default_sensor``
#: (README, "The sensor model")
DEFAULT_SENSOR_NAME = "adaptive"


def default_sensor(geometry=PIONEER_3DX) -> SensorModel:
    """The sonar model of a run, and of a replay whose log names none: ``adaptive``, the shipped
    calibrated mixture (fitted on this project's simulated worlds) and the same mixture without
    its biases as two starting points that the filter re-estimates from its own posterior while
    it runs, using the one the readings favour (localization.adaptive), served on
    ``geometry``'s ring by mounting. Docs: docs/sensor-model.md."""
    return sensor_model_from_spec("adaptive").for_ring([s.theta for s in geometry.sonars])


#: the localization filters a run can use: the grid Bayes filter, Monte Carlo localization
FILTERS = ("grid", "mcl")


class RunError(BeliefbotError):
    """A run that cannot start as asked (conflicting options, an unusable output folder)."""


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides a run. kidnap_at: the step before which a simulated robot is
    kidnapped ("auto": halfway for a simulated robot on a run long enough to see it, never
    otherwise; None: never)."""

    robot: str = "sim:tutorial"
    world: str | None = None
    #: None: the lab's 20 x 20 x 20 on the lab's rooms, cells of about 10 cm and 5 degrees elsewhere
    grid: tuple[int, int, int] | None = None
    update_every: int = DEFAULT_UPDATE_EVERY
    steps: int = 500
    seed: int = 0
    #: None: ``default_sensor`` for the robot's ring
    sensor: SensorModel | None = None
    motion: MotionModel = field(default_factory=MotionModel)
    kidnap_at: int | str | None = "auto"
    #: where a simulated robot starts: "random" (a seeded free pose; the filter starts uniform
    #: either way) or "map" (the map's start pose)
    start: str = "random"
    #: "wander" (avoid-and-wander) or "stay" (never move)
    behavior: str = "wander"
    video: bool = True
    #: "mp4" (H.264) or "webm" (VP9): the video's format, belief.mp4 or belief.webm
    video_format: str = "mp4"
    fps: float = 5.0
    progress: bool | None = None
    #: the robot type (a name or an ARIA .p file), whose sonars the filter hears; None: the one
    #: the robot's URL names with robot=, else for a Pioneer (serial:, tcp:) the one it names
    #: in SYNC2 (``identify_type``), else the lab's (p3dx-front, the front ring of 8)
    robot_type: str | None = None
    #: "grid" (GridFilter over ``grid``) or "mcl" (ParticleFilter with ``mcl``'s settings)
    filter: str = "grid"
    mcl: MclConfig = field(default_factory=MclConfig)
    #: what a robot whose link is lost does (attempts 0: the run ends); a simulated robot has no link
    reconnect: ReconnectPolicy = field(default_factory=ReconnectPolicy)


@dataclass(frozen=True)
class RunPlan:
    """A RunConfig checked and resolved: the map, the world as the log will name it, the kidnap."""

    config: RunConfig
    world: Map
    #: a built-in world's name, or the absolute path of the map file
    world_spec: str
    #: the world named by a sim: URL and its query, None for other robots
    sim_world: str | None
    sim_query: dict
    kidnap_at: int | None
    #: the robot type, and whether the robot's URL names it already
    robot_type: RobotType = robot_type(LAB_TYPE)
    type_in_url: bool = False
    #: where the type came from, for the run's first line ("--robot-type", "the robot's SYNC2", ...)
    type_source: str = "the lab's default"

    def describe_ring(self) -> str:
        """The robot type and the sonars the filter hears, in a few words."""
        return (f"robot type {self.robot_type.name} ({self.type_source}): the filter hears "
                f"{self.robot_type.n_sonars} sonars")


@dataclass
class RunResult:
    """What a run produced: the updates, a summary, and where its files are (None: none written)."""

    updates: list[Update]
    summary: RunSummary
    out_dir: Path | None
    #: why the run ended early at someone's request (Brain.stopped_by), else None
    stopped_by: str | None = None
    #: the gaps in the link the run survived
    gaps: list[GapRecord] = field(default_factory=list)
    #: what an adaptive sonar model learnt (hooks.learnt_record), None for a fixed one
    sensor_learnt: dict | None = None


def world_spec(name: str) -> str:
    """How a run log names its world: a built-in name as it is, a map file by absolute path."""
    if name in builtin_worlds() and not Path(name).exists():
        return name
    return str(Path(name).resolve())


#: the URL schemes of a Pioneer spoken to over P2OS, which names its type in its SYNC2 reply
PIONEER_SCHEMES = ("serial", "tcp")


def identify_type(url: str) -> tuple[RobotType, str]:
    """The type of the Pioneer at ``url`` as its SYNC2 reply names it, and the names themselves
    ("AMRISim Pioneer p3dx"): a sync alone, no OPEN (PioneerRobot.identify), so the robot is
    never left open and idle while the filter is built for its ring; the run connects later."""
    identity = identify_serial_url(url)
    return type_for(identity.subclass), f"{identity.name} {identity.robot_class} {identity.subclass}"


def run_grid(world: Map, grid: tuple[int, int, int] | None = None) -> tuple[int, int, int]:
    """The grid of a run or a replay on ``world``: ``grid`` if one was chosen, else
    ``default_shape`` (the lab's 20 x 20 x 20 on the lab's rooms, cells of about 10 cm and 5
    degrees on anything larger)."""
    return tuple(grid) if grid is not None else default_shape(world)


def check_memory(shape: tuple[int, int, int], n_sonars: int, video: bool) -> None:
    """RunError if a grid filter over ``shape`` would need more memory than the machine has."""
    need, have = run_bytes(shape, n_sonars, video), available_memory_bytes()
    if have is not None and need > have:
        raise RunError(f"--grid {'x'.join(map(str, shape))}: the run would need {need / 1e6:,.0f} MB, more "
                       f"than the {have / 1e6:,.0f} MB this machine has available; choose a coarser grid")


def plan(config: RunConfig) -> RunPlan:
    """Check every option of a run before anything is opened or written; one-line errors.

    A Pioneer URL that names no type (neither --robot-type nor robot=) is identified here: a
    sync alone reads the type from SYNC2 and the link is closed (``identify_type``), after
    every other option has been checked."""
    scheme, rest = split_url(config.robot)
    if scheme == "replay":
        raise RunError(f"--robot {config.robot}: to re-run the filter over a log, use `beliefbot replay LOG`")
    sim_world, sim_query = (split_query(rest) if scheme == "sim" else (None, {}))
    name = config.world or sim_world or "tutorial"
    # what the walls are made of, where the URL says (sim:office?surface=smooth): part of the map
    surface = sim_query.get("surface")
    world = load_map(name, surface=surface)
    if sim_world is not None and config.world is not None and sim_world != config.world:
        if load_map(sim_world, surface=surface).content_hash != world.content_hash:
            raise RunError(f"--world {config.world} is not the simulated robot's world {sim_world!r}")
    if not (isinstance(config.seed, int) and config.seed >= 0):
        raise RunError(f"seed {config.seed!r}: expected an integer >= 0")
    if not (math.isfinite(config.fps) and config.fps > 0):
        raise RunError(f"fps {config.fps!r}: expected a positive number of frames per second")
    if config.video_format not in VIDEO_FORMATS:
        raise RunError(f"video format {config.video_format!r}: expected one of {', '.join(VIDEO_FORMATS)}")
    if config.behavior not in BEHAVIORS:
        raise RunError(f"behavior {config.behavior!r}: expected one of {', '.join(BEHAVIORS)}")
    if config.start not in STARTS:
        raise RunError(f"start {config.start!r}: expected one of {', '.join(STARTS)}")
    if config.filter not in FILTERS:
        raise RunError(f"filter {config.filter!r}: expected one of {', '.join(FILTERS)}")
    if config.update_every < 1 or config.steps < 1:
        raise RunError("steps and update_every must be positive")
    in_url = split_query(rest)[1].get("robot")
    if in_url is not None and config.robot_type is not None and in_url != config.robot_type:
        raise RunError(f"--robot-type {config.robot_type} but the robot URL says robot={in_url}")
    kidnap_at = _kidnap_step(config, sim_world)
    if in_url is not None or config.robot_type is not None:
        kind = robot_type(in_url or config.robot_type)
        source = "robot= in its URL" if in_url is not None else "--robot-type"
    elif scheme in PIONEER_SCHEMES:
        kind, names = identify_type(config.robot)
        source = f"named by the robot's SYNC2: {names}"
    else:
        kind, source = robot_type(LAB_TYPE), "the lab's default"
    shape = run_grid(world, config.grid)
    where = f"sensor model {config.sensor.model}" if config.sensor is not None else "sensor model"
    sensor = config.sensor or default_sensor(kind.geometry)
    try:
        sensor = sensor.for_ring([s.theta for s in kind.geometry.sonars], source=where)
    except BeliefbotError as exc:
        raise RunError(str(exc)) from None
    sensor.check_sonars(kind.n_sonars, source=where)
    config = replace(config, sensor=sensor)
    if config.filter == "grid":
        check_memory(shape, kind.n_sonars, config.video)
    config = replace(config, grid=shape)
    return RunPlan(config, world, world_spec(name), sim_world, sim_query, kidnap_at, kind, in_url is not None,
                   source)


#: what a run's process holds beside the filter and the belief copies, rounded up: Python,
#: numpy, numba's kernels, PyBullet, the map, the video encoder (from the peak resident memory
#: of short runs, the tutorial and the 66,000-wall building; figures in docs/benchmarks.md)
RUN_PROCESS_BYTES = 400_000_000


def run_bytes(shape: tuple[int, int, int], n_sonars: int, video: bool) -> int:
    """Bytes a grid run needs: the filter (``filter_bytes``), the public copy of the belief
    each update's figures read, with video the likelihood the frame draws, and the process
    around them (RUN_PROCESS_BYTES)."""
    cells = shape[0] * shape[1] * shape[2]
    return filter_bytes(shape, n_sonars) + 8 * cells * (2 if video else 1) + RUN_PROCESS_BYTES


def _kidnap_step(config: RunConfig, sim_world: str | None) -> int | None:
    if config.kidnap_at == "auto":
        # halfway, if an update comes before it and a few after it
        long_enough = sim_world is not None and config.steps >= 4 * config.update_every
        return config.steps // 2 if long_enough else None
    if config.kidnap_at is None:
        return None
    if sim_world is None:
        raise RunError(f"--kidnap-at: only a simulated robot (sim:) can be kidnapped, not {config.robot}")
    if not 0 < int(config.kidnap_at) <= config.steps:
        raise RunError(f"--kidnap-at {config.kidnap_at}: expected a step in 1..{config.steps}")
    return int(config.kidnap_at)


def sim_options(p: RunPlan, rng: np.random.Generator) -> dict:
    """Keyword options for the robot: its type, and for a simulated robot the run's seed and
    start, unless its URL sets them, and the plan's map where it was read from the URL's world
    (not read again; a --world naming another file may differ in what the hash leaves out)."""
    options: dict = {} if p.type_in_url else {"robot": p.robot_type}
    if p.sim_world is None:
        return options
    if p.config.world in (None, p.sim_world):
        options["map"] = p.world
    if "seed" not in p.sim_query:
        options["seed"] = p.config.seed
    if "start" not in p.sim_query and p.config.start == "random":
        options["start"] = p.world.random_free_pose(rng, p.robot_type.geometry.radius + 0.15)
    return options


def make_filter(world: Map, grid_shape: tuple[int, int, int], sensor: SensorModel, motion: MotionModel,
                geometry, *, kind: str = "grid", mcl: MclConfig = MclConfig(),
                seed: int | None = None, progress: bool | None = None) -> Filter:
    """The run's filter: a GridFilter of grid_shape (its table built with a bar on a terminal,
    ``progress``), or (kind "mcl") a ParticleFilter drawing from ``filter_rng(seed)``."""
    # a model learnt on another ring serves this one by mounting (RangeBeamSensor.for_ring)
    sensor = sensor.for_ring([s.theta for s in geometry.sonars])
    if kind == "mcl":
        return ParticleFilter(world, geometry, rng=filter_rng(seed), motion=motion, sensor=sensor, config=mcl)
    grid = PoseGrid(world, *grid_shape, geometry=geometry)
    return GridFilter.for_grid(grid, motion=motion, sensor=sensor, progress=progress)


def filter_rng(seed: int | None) -> np.random.Generator:
    """The particle filter's generator for a run's seed: the live run and its replay share it."""
    return np.random.default_rng(np.random.SeedSequence(seed or 0).spawn(4)[3])


def frame_renderer(brain: Brain, update: Update) -> np.ndarray:
    return brain.filter.render_frame(update=update.index, step=update.step, previous_best=update.previous_best,
                                     delta=update.delta, true_pose=update.true_pose, estimate=update.estimate)


def choose_out_dir(out: str | Path | None, default_name: str, root: str | Path = "runs") -> Path:
    """``out`` if given (it must be new or an empty folder), else root/default_name, numbered
    if taken. Nothing is created: ``run`` makes the folder when it starts writing."""
    if out is not None:
        path = Path(out)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise RunError(f"--out {path}: exists and is not an empty folder; choose another")
        return path
    path = Path(root) / default_name
    n = 2
    while path.exists():
        path = Path(root) / f"{default_name}-{n}"
        n += 1
    return path


def run(config: RunConfig | RunPlan, out_dir: Path | None = None, *, live: LiveHook | None = None) -> RunResult:
    """Run the brain with localization; write the run's files into ``out_dir`` if given.

    The brain comes first: map, grid, table and filter are built for the plan's robot type
    before the robot is opened, so a Pioneer is not left open and idle while its table is built;
    it is opened when the brain can step. Nothing is written (and ``out_dir`` is not created)
    before the filter is built and the robot is open, so a run refused or unable to connect
    leaves no trace. Once the log and metrics are written, report.html is made from them, also
    for a run that stopped early. ``live``: a live view's hook (its renderer, a FrameCache, then
    draws each frame once for it and the video).
    """
    p = config if isinstance(config, RunPlan) else plan(config)
    config = p.config
    seeds = np.random.SeedSequence(config.seed).spawn(3)
    filt = make_filter(p.world, config.grid, config.sensor, config.motion, p.robot_type.geometry,
                       kind=config.filter, mcl=config.mcl, seed=config.seed, progress=config.progress)
    finished = False
    try:
        brain, kidnap = _run_brain(p, config, seeds, out_dir, live, filt)
        finished = True
    finally:
        if out_dir is not None and (out_dir / "metrics.json").exists():
            if finished:
                write_run_report(out_dir, p.world)
            elif _has_steps(out_dir):
                try:
                    write_run_report(out_dir, p.world)
                # the report of a run that stopped early is a nicety: the error that stopped the
                # run is the one to raise, not one from drawing its figures (that one is logged)
                except Exception as exc:
                    log.warning("%s: no report.html for the stopped run (%s: %s)", out_dir,
                                type(exc).__name__, exc)
    kidnap_update = kidnap.kidnap_update if kidnap else None
    if kidnap_update is None and live is not None and live.kidnaps():
        kidnap_update = live.kidnaps()[0]["update"]
    return RunResult(brain.updates, run_summary(brain, kidnap_update), out_dir, brain.stopped_by, list(brain.gaps),
                     learnt_record(filt.learner))


def _has_steps(run_dir: Path) -> bool:
    """Whether a run folder's log recorded a step (a header line and at least one more)."""
    try:
        with open(run_dir / "log.jsonl", encoding="utf-8", errors="replace") as f:
            return sum(1 for _ in zip(range(2), f)) == 2
    except OSError:
        return False


def write_run_report(run_dir: Path, world: Map | None = None) -> ReportFiles:
    """report.html of a run folder, from its log.jsonl and metrics.json."""
    log, metrics = read_run_dir(run_dir)
    return write_report(run_dir, log, metrics, world=world)


def _run_brain(p: RunPlan, config: RunConfig, seeds, out_dir: Path | None, live: LiveHook | None, filt):
    with ExitStack() as stack:  # the robot is stopped and closed whatever happens below
        options = sim_options(p, np.random.default_rng(seeds[2]))
        robot = stack.enter_context(open_robot(config.robot, **options))
        if not robot.geometry.same_as(p.robot_type.geometry):
            raise RunError(f"{config.robot}: the robot's ring ({robot.geometry.name}, {robot.geometry.n_sonars} "
                           f"sonars) is not the one the filter was built for ({p.robot_type.name}, "
                           f"{p.robot_type.n_sonars} sonars); give --robot-type")
        if p.sim_world is None and config.reconnect.attempts != 0:
            # the wrapper owns the robot from here (and closes whichever one is open at the end)
            robot = stack.enter_context(ReconnectingRobot(
                robot, lambda: open_robot(config.robot, **options), config.reconnect, name=config.robot))
        hooks: list[Hook] = [] if live is None else [live]
        frames = frame_renderer if live is None else live.render
        if config.progress is not False:
            hooks.append(ProgressHook(config.steps, desc=f"run {p.world.name}"))
        kidnap = None
        if p.kidnap_at is not None:
            kidnap = KidnapHook(p.kidnap_at, p.world, rng=np.random.default_rng(seeds[1]),
                                clearance_m=robot.geometry.radius + 0.1)
            hooks.append(kidnap)
        if out_dir is not None:
            try:
                out_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise RunError(f"{out_dir}: cannot create the run folder ({exc.strerror})") from None
            if config.video:
                hooks.append(VideoHook(out_dir / f"belief.{config.video_format}", out_dir / "belief.png",
                                       frames, fps=config.fps))
            hooks.append(MetricsHook(out_dir / "metrics.json", kidnap,
                                     extra={"world": p.world_spec, "seed": config.seed},
                                     hand_kidnaps=None if live is None else live.kidnaps))
            settings = ReplaySettings(world=p.world_spec, grid=tuple(config.grid), update_every=config.update_every,
                                      sensor=config.sensor, motion=config.motion, filter=config.filter,
                                      mcl=config.mcl)
            robot = stack.enter_context(RecordingRobot(
                robot, out_dir / "log.jsonl", map_name=p.world.name, map_hash=p.world.content_hash,
                url=config.robot, seed=config.seed,
                extra={**settings.to_header(), "kidnap_at": p.kidnap_at, "surface": p.sim_query.get("surface")}))
        behavior = AvoidAndWander(rng=np.random.default_rng(seeds[0])) if config.behavior == "wander" else Stay()
        brain = Brain(robot, filt, behavior=behavior, update_every=config.update_every, hooks=hooks,
                      keep_out=KeepOutRanges.for_map(p.world, p.robot_type.geometry))
        brain.run(config.steps)
    return brain, kidnap


@dataclass(frozen=True)
class ReplaySettings:
    """Filter settings of a run, as its log's header records them; None: not given."""

    world: str | None = None
    grid: tuple[int, int, int] | None = None
    update_every: int | None = None
    sensor: SensorModel | None = None
    motion: MotionModel | None = None
    filter: str | None = None
    mcl: MclConfig | None = None

    def to_header(self) -> dict:
        return {"world": self.world, "grid": list(self.grid), "update_every": self.update_every,
                "sensor_model": self.sensor.to_dict(), "motion_model": self.motion.to_dict(),
                "filter": self.filter, "mcl": self.mcl.to_dict()}

    @classmethod
    def from_header(cls, extra: dict, source: str) -> ReplaySettings:
        """The settings a log's header recorded, each checked; errors name the log and the field."""
        def field_error(name: str, expected: str):
            return LogError(f"{source}: line 1: field '{name}': expected {expected}, got {extra[name]!r}")

        world = extra.get("world")
        if world is not None and not isinstance(world, str):
            raise field_error("world", "a world name or map path")
        grid = extra.get("grid")
        if grid is not None:
            if not (isinstance(grid, list) and len(grid) == 3
                    and all(isinstance(k, int) and not isinstance(k, bool) and k > 0 for k in grid)):
                raise field_error("grid", "[nx, ny, ntheta], positive integers")
            grid = tuple(grid)
        update_every = extra.get("update_every")
        if update_every is not None and not (isinstance(update_every, int) and update_every > 0):
            raise field_error("update_every", "a positive integer")
        kind = extra.get("filter")
        if kind is not None and kind not in FILTERS:
            raise field_error("filter", f"one of {', '.join(FILTERS)}")
        sensor = motion = mcl = None
        try:
            if extra.get("mcl") is not None:
                mcl = MclConfig.from_dict(extra["mcl"], source=f"{source}: mcl")
            if extra.get("sensor_model") is not None:
                sensor = sensor_model_from_dict(extra["sensor_model"], source=f"{source}: sensor_model")
            if extra.get("motion_model") is not None:
                motion = MotionModel.from_dict(extra["motion_model"], source=f"{source}: motion_model")
        except BeliefbotError as exc:
            raise LogError(str(exc)) from None
        return cls(world, grid, update_every, sensor, motion, kind, mcl)

    def over(self, base: ReplaySettings) -> ReplaySettings:
        """These settings, with ``base``'s where these are None."""
        return ReplaySettings(*(a if a is not None else b for a, b in zip(
            (self.world, self.grid, self.update_every, self.sensor, self.motion, self.filter, self.mcl),
            (base.world, base.grid, base.update_every, base.sensor, base.motion, base.filter, base.mcl))))


def log_world(log: RunLog, world: str | None = None) -> Map:
    """The map a log was recorded in: ``world`` if given, else the built-in world or map file its
    header names (or a map file of that name beside the log), checked against the recorded hash."""
    if world is None:
        name = ReplaySettings.from_header(log.header.extra, str(log.path)).world or log.header.map_name
        candidates = [name] if name in builtin_worlds() else [name, str(log.path.parent / Path(name).name)]
        world = next((c for c in candidates if c in builtin_worlds() or Path(c).exists()), None)
        if world is None:
            raise RunError(f"{log.path}: recorded in world {name!r}, which is neither built in nor found "
                           "(nor beside the log); give --world")
    # a run in a world whose surfaces its URL set records them (None: the map file's own)
    found = load_map(world, surface=log.header.extra.get("surface"))
    if found.content_hash != log.header.map_hash:
        raise ReplayError(f"{log.path}: recorded in map '{log.header.map_name}' (hash {log.header.map_hash}), "
                          f"not in '{found.name}' (hash {found.content_hash})")
    return found


@dataclass(frozen=True)
class ReplayPlan:
    """A replay resolved: the log, its map, and every filter setting (``settings.grid`` chosen
    by ``run_grid`` where neither the caller nor the header gives one)."""

    log: RunLog
    world: Map
    settings: ReplaySettings

    def describe(self, video: bool = False) -> str:
        """The replay's first line: the grid and its memory as a run's, or the particles."""
        n = self.log.header.geometry.n_sonars
        if self.settings.filter == "mcl":
            mcl = self.settings.mcl
            return f"{self.world.name}: mcl, {mcl.min_particles}-{mcl.max_particles} particles, {n} sonars"
        return (f"{describe_grid(self.world, self.settings.grid, n)}, the replay about "
                f"{run_bytes(self.settings.grid, n, video) / 1e6:,.0f} MB, {n} sonars")


def plan_replay(log: str | Path | RunLog, settings: ReplaySettings = ReplaySettings(), *,
                video: bool = False) -> ReplayPlan:
    """A replay's log, map and settings: ``settings`` over what the log's header recorded, the
    grid and (where the log names none) the sonar model as a run on that map would choose them;
    a grid the machine cannot hold is refused."""
    log = log if isinstance(log, RunLog) else read_log(log)
    recorded = ReplaySettings.from_header(log.header.extra, str(log.path))
    chosen = settings.over(recorded).over(ReplaySettings(
        update_every=DEFAULT_UPDATE_EVERY, motion=MotionModel(),
        filter="grid", mcl=MclConfig()))
    world = log_world(log, settings.world)
    chosen = replace(chosen, grid=run_grid(world, chosen.grid))
    if chosen.sensor is None:  # a log recorded elsewhere (an import's): the model run would choose
        chosen = replace(chosen, sensor=default_sensor(log.header.geometry))
    if chosen.filter == "grid":
        check_memory(chosen.grid, log.header.geometry.n_sonars, video)
    return ReplayPlan(log, world, chosen)


def replay(log: str | Path | RunLog | ReplayPlan, settings: ReplaySettings = ReplaySettings(), *,
           hooks: list[Hook] | None = None, video_path: Path | None = None, fps: float = 5.0,
           report_path: Path | None = None, seed: int | None = None) -> RunResult:
    """Re-run the filter over a recorded run, through the same brain loop as the live run.

    ``settings`` override what the log's header recorded (see ``plan_replay``; a ReplayPlan is
    replayed as it is). ``seed``: the particle filter's seed, the log's own by default (a live
    run's particles are reproduced only with it). ``video_path``: a .mp4 (H.264) or .webm (VP9) of the replay's frames;
    ``report_path``: a report page of the replay (its figures beside it, named after it),
    showing ``video_path`` if given.
    """
    p = log if isinstance(log, ReplayPlan) else plan_replay(log, settings, video=video_path is not None)
    log, world, chosen = p.log, p.world, p.settings
    robot = ReplayRobot(log, map=world)
    if robot.steps_left == 0:
        raise RunError(f"{log.path}: the log holds no steps to replay")
    filt = make_filter(world, chosen.grid, chosen.sensor, chosen.motion, robot.geometry, kind=chosen.filter,
                       mcl=chosen.mcl, seed=log.header.seed if seed is None else seed)
    all_hooks = list(hooks or [])
    if video_path is not None:
        all_hooks.append(VideoHook(video_path, None, frame_renderer, fps=fps))
    brain = Brain(robot, filt, behavior=None, update_every=chosen.update_every, hooks=all_hooks)
    brain.run(robot.steps_left - 1)
    # the first kidnapping the log records (by script or from the live page), else the one its
    # header planned (a log from before kidnap lines, or cut off before the kidnapping)
    at_step = log.kidnaps[0].step if log.kidnaps else log.header.extra.get("kidnap_at")
    kidnap_update = unreached = None
    if isinstance(at_step, int):
        # the kidnapping came before step at_step: the log's later steps were taken after it
        if len(log.steps) > at_step:
            kidnap_update = sum(1 for u in brain.updates if u.step <= at_step)
        else:
            unreached = at_step
    summary = run_summary(brain, kidnap_update, ended_before_kidnap_step=unreached)
    if report_path is not None:
        metrics = {"updates": [update_record(u) for u in brain.updates],
                   "summary": {**summary.to_dict(), "steps": brain.steps_taken, "completed": True}}
        shown = chosen.to_header()
        write_report(report_path.parent, log, metrics, name=report_path.stem, world=world, video=video_path,
                     find_video=False, settings=shown, title=f"beliefbot replay of {log.path}")
    return RunResult(brain.updates, summary, None, gaps=list(brain.gaps), sensor_learnt=learnt_record(filt.learner))
