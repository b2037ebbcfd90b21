"""A localization run put together: robot, map, grid, table, filter, brain and its outputs.

``run()`` is what ``beliefbot run`` and the experiments do; ``replay()`` re-runs the filter
over a recorded log through the same brain loop, so a simulated run replays to the same
estimates. A run directory holds log.jsonl, belief.mp4 (one frame per update), metrics.json
and belief.png (the last frame).
"""

from __future__ import annotations

import dataclasses
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beliefbot.localization import (GaussianSensor, GridFilter, MotionModel, PoseGrid, SensorModel,
                                    expected_ranges, render_frame)
from beliefbot.localization.sensor import sensor_model_from_dict
from beliefbot.maps import PIONEER_3DX, BeliefbotError, Map, load_map
from beliefbot.robot import RecordingRobot, ReplayRobot, open_robot, split_query, split_url

from .brain import Brain, Hook, Update
from .hooks import KidnapHook, MetricsHook, ProgressHook, VideoHook, run_summary
from .scoring import RunSummary
from .wander import AvoidAndWander

#: the lab's sonar model
LAB_SENSOR = GaussianSensor(sigma_m=0.5)


class RunError(BeliefbotError):
    """A run that cannot start as asked (conflicting options, an unusable output folder)."""


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides a run. kidnap_at: the step before which a simulated robot is
    kidnapped ("auto": halfway for a simulated robot, never otherwise; None: never)."""

    robot: str = "sim:tutorial"
    world: str | None = None
    grid: tuple[int, int, int] = (20, 20, 20)
    update_every: int = 5
    steps: int = 500
    seed: int = 0
    sensor: SensorModel = LAB_SENSOR
    motion: MotionModel = field(default_factory=MotionModel)
    kidnap_at: int | str | None = "auto"
    #: where a simulated robot starts: "random" (a seeded free pose; the filter starts uniform
    #: either way) or "map" (the map's start pose)
    start: str = "random"
    video: bool = True
    fps: float = 5.0
    progress: bool | None = None


@dataclass
class RunResult:
    """What a run produced: the updates, a summary, and where its files are (None: none written)."""

    updates: list[Update]
    summary: RunSummary
    out_dir: Path | None
    kidnap_update: int | None = None


def _is_sim(url: str) -> bool:
    return split_url(url)[0] == "sim"


def resolve_world(config: RunConfig) -> tuple[str, Map]:
    """The map a run localizes in: --world, else the simulated robot's world, else tutorial."""
    robot_world = None
    if _is_sim(config.robot):
        robot_world = split_query(split_url(config.robot)[1])[0]
    name = config.world or robot_world or "tutorial"
    world = load_map(name)
    if robot_world is not None and config.world is not None:
        if load_map(robot_world).content_hash != world.content_hash:
            raise RunError(f"--world {config.world} is not the simulated robot's world {robot_world!r}")
    return name, world


def kidnap_step(config: RunConfig) -> int | None:
    if config.kidnap_at == "auto":
        return config.steps // 2 if _is_sim(config.robot) else None
    if config.kidnap_at is not None:
        if not _is_sim(config.robot):
            raise RunError(f"--kidnap-at: only a simulated robot (sim:) can be kidnapped, not {config.robot}")
        if not 0 < int(config.kidnap_at) <= config.steps:
            raise RunError(f"--kidnap-at {config.kidnap_at}: expected a step in 1..{config.steps}")
        return int(config.kidnap_at)
    return None


def sim_options(config: RunConfig, world: Map, rng: np.random.Generator) -> dict:
    """Keyword options for a simulated robot: the run's seed and start, unless its URL sets them."""
    if not _is_sim(config.robot):
        return {}
    if config.start not in ("random", "map"):
        raise RunError(f"start {config.start!r}: expected random or map")
    query = split_query(split_url(config.robot)[1])[1]
    options: dict = {}
    if "seed" not in query:
        options["seed"] = config.seed
    if "start" not in query and config.start == "random":
        options["start"] = world.random_free_pose(rng, PIONEER_3DX.radius + 0.15)
    return options


def make_filter(world: Map, grid_shape: tuple[int, int, int], sensor: SensorModel, motion: MotionModel,
                geometry) -> GridFilter:
    grid = PoseGrid(world, *grid_shape, geometry=geometry)
    return GridFilter(grid, expected_ranges(world, grid, geometry), motion=motion, sensor=sensor)


def frame_renderer(brain: Brain, update: Update) -> np.ndarray:
    f = brain.filter
    return render_frame(f.grid, f.belief, f.likelihood(), update=update.index, step=update.step,
                        previous_best=update.previous_best, delta=update.delta, true_pose=update.true_pose)


def _out_files(out_dir: Path | None, video: bool) -> dict:
    if out_dir is None:
        return {}
    files = {"log": out_dir / "log.jsonl", "metrics": out_dir / "metrics.json"}
    if video:
        files.update(video=out_dir / "belief.mp4", png=out_dir / "belief.png")
    return files


def prepare_out_dir(out: str | Path | None, default_name: str, root: str | Path = "runs") -> Path:
    """``out`` if given (it must be new or empty), else root/default_name, numbered if taken."""
    if out is not None:
        path = Path(out)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise RunError(f"--out {path}: exists and is not an empty folder; choose another")
    else:
        path = Path(root) / default_name
        n = 2
        while path.exists():
            path = Path(root) / f"{default_name}-{n}"
            n += 1
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"{path}: cannot create the run folder ({exc.strerror})") from None
    return path


def run(config: RunConfig, out_dir: Path | None = None) -> RunResult:
    """Run the brain with localization; write the run's files into ``out_dir`` if given."""
    world_name, world = resolve_world(config)
    at_step = kidnap_step(config)
    seeds = np.random.SeedSequence(config.seed).spawn(3)
    robot_kwargs = sim_options(config, world, np.random.default_rng(seeds[2]))
    files = _out_files(out_dir, config.video)
    with ExitStack() as stack:  # the robot is stopped and closed whatever happens below
        robot = stack.enter_context(open_robot(config.robot, **robot_kwargs))
        if files:
            header_extra = {"world": world_name, "grid": list(config.grid), "update_every": config.update_every,
                            "sensor_model": config.sensor.to_dict(),
                            "motion_model": dataclasses.asdict(config.motion), "kidnap_at": at_step}
            robot = stack.enter_context(RecordingRobot(robot, files["log"], map=world, url=config.robot,
                                                       seed=config.seed, extra=header_extra))
        filt = make_filter(world, config.grid, config.sensor, config.motion, robot.geometry)
        hooks: list[Hook] = []
        if config.progress is not False:
            hooks.append(ProgressHook(config.steps, desc=f"run {world_name}"))
        kidnap = None
        if at_step is not None:
            kidnap = KidnapHook(at_step, world, rng=np.random.default_rng(seeds[1]),
                                clearance_m=robot.geometry.radius + 0.1)
            hooks.append(kidnap)
        if files:
            hooks.append(MetricsHook(files["metrics"], kidnap, extra={"world": world_name, "seed": config.seed}))
        if "video" in files:
            hooks.append(VideoHook(files["video"], files["png"], frame_renderer, fps=config.fps))
        brain = Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(seeds[0])),
                      update_every=config.update_every, hooks=hooks)
        brain.run(config.steps)
    kidnap_update = kidnap.kidnap_update if kidnap else None
    return RunResult(brain.updates, run_summary(brain, kidnap_update), out_dir, kidnap_update)


@dataclass(frozen=True)
class ReplaySettings:
    """Filter settings of a replay; None takes what the log's header recorded."""

    world: str | None = None
    grid: tuple[int, int, int] | None = None
    update_every: int | None = None
    sensor: SensorModel | None = None
    motion: MotionModel | None = None


def replay(log_path: str | Path, settings: ReplaySettings = ReplaySettings(), *,
           hooks: list[Hook] | None = None, video_path: Path | None = None, fps: float = 5.0) -> RunResult:
    """Re-run the filter over a recorded run, through the same brain loop as the live run."""
    probe = ReplayRobot(log_path)
    extra = probe.header.extra
    world_name = settings.world or extra.get("world") or probe.header.map_name
    world = load_map(world_name)
    robot = ReplayRobot(log_path, map=world)
    grid = settings.grid or tuple(extra.get("grid", (20, 20, 20)))
    update_every = settings.update_every or int(extra.get("update_every", 5))
    sensor = settings.sensor or (sensor_model_from_dict(extra["sensor_model"], source=f"{log_path}: sensor_model")
                                 if "sensor_model" in extra else LAB_SENSOR)
    motion = settings.motion or (MotionModel(**extra["motion_model"]) if "motion_model" in extra else MotionModel())
    filt = make_filter(world, grid, sensor, motion, robot.geometry)
    all_hooks = list(hooks or [])
    if video_path is not None:
        all_hooks.append(VideoHook(video_path, None, frame_renderer, fps=fps))
    brain = Brain(robot, filt, behavior=None, update_every=update_every, hooks=all_hooks)
    if robot.steps_left == 0:
        raise RunError(f"{log_path}: the log holds no steps to replay")
    brain.run(robot.steps_left - 1)
    at_step = extra.get("kidnap_at")
    kidnap_update = None if at_step is None else sum(1 for u in brain.updates if u.step <= at_step)
    return RunResult(brain.updates, run_summary(brain, kidnap_update), None, kidnap_update)
