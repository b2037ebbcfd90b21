"""SimRobot: the Robot interface over PioneerSim, in fixed-time steps; ``sim:`` robot URLs."""

from __future__ import annotations

import dataclasses
import math
import time
import types
import typing

import numpy as np

from beliefbot.maps import (PIONEER_3DX, SURFACES, Map, MapError, Pose, RobotGeometry, RobotType,
                            load_map, robot_type)
from beliefbot.robot import Robot, RobotURLError, split_query, split_url

from .errors import SimError
from .odometry import OdometryModel
from .pioneer import DriveModel, PioneerSim
from .sonar import PRESETS, SonarModel

#: default length of a fixed-time step [s]: at 0.3 m/s, 15 cm, a grid cell's width or less
DEFAULT_STEP_S = 0.5


class SimRobot(Robot):
    """A simulated Pioneer, driven in the fixed-time steps of DESIGN.md.

    ``step(forward, rotate)`` drives for ``step_duration_s``, commands a stop, waits until the
    drive has ramped down, waits for the ring to fire every sonar once more (n_sonars x
    ``sonar.fire_interval_s``), then reads all sonars. With the default drive, a step moves
    the true pose by forward x step_duration_s and rotate x step_duration_s (in the robot's
    frame, along the arc) whenever the step is longer than the ramp (speed / acceleration).

    ``sonar``: the SonarModel, None for ``SonarModel.realistic()``.
    Randomness: ``rng``, else ``numpy.random.default_rng(seed)`` (seed 0 when neither is given).
    Same seed, same commands: the same readings, bit for bit. Headless it runs as fast as it
    can; with ``gui`` (a PyBullet window, for someone at a desk) each step keeps to real time.
    """

    def __init__(self, map: Map, *, rng: np.random.Generator | None = None, seed: int | None = None,
                 step_duration_s: float = DEFAULT_STEP_S, geometry: RobotGeometry = PIONEER_3DX,
                 start: Pose | None = None, sonar: SonarModel | None = None,
                 odometry: OdometryModel = OdometryModel(), drive: DriveModel = DriveModel(),
                 gui: bool = False):
        if rng is not None and seed is not None:
            raise SimError("give SimRobot an rng or a seed, not both")
        if rng is None:
            seed = 0 if seed is None else seed
            if isinstance(seed, bool) or not (isinstance(seed, (int, np.integer)) and seed >= 0):
                raise SimError(f"seed = {seed!r}: expected an integer >= 0")
            rng = np.random.default_rng(seed)
        if not (isinstance(step_duration_s, (int, float)) and math.isfinite(step_duration_s)
                and step_duration_s > 0):
            raise SimError(f"step_duration_s = {step_duration_s!r}: expected a positive number "
                           "of seconds")
        #: the seed the rng came from (for run logs); None when an rng was handed in
        self.seed = None if seed is None else int(seed)
        self.map = map
        self.geometry = geometry
        self.step_duration_s = float(step_duration_s)
        self._gui = gui
        self._stalled = False
        self.sim = PioneerSim(map, geometry=geometry, start=start, sonar=sonar, odometry=odometry,
                              drive=drive, rng=rng, gui=gui)
        try:
            self._sonar = self.sim.fire_sonars()
        except BaseException:
            self.sim.close()
            raise
        self._opened_s = time.monotonic()

    def step(self, forward: float, rotate: float) -> None:
        sim = self.sim
        stall_before = sim.stall_time_s
        sim.set_velocity(forward, rotate)
        sim.advance(self.step_duration_s)
        sim.set_velocity(0.0, 0.0)
        sim.advance(sim.stopping_time_s)
        while sim.moving:
            sim.advance(sim.physics_dt_s)
        self._stalled = sim.stall_time_s > stall_before
        # the ring fires one sonar at a time; a full fresh set takes n x fire_interval_s
        self._sonar = sim.fire_ring()
        if self._gui:
            # someone is watching: keep to real time (headless runs go as fast as they can)
            time.sleep(max(0.0, sim.time_s - (time.monotonic() - self._opened_s)))

    def sonar(self) -> np.ndarray:
        return self._sonar.copy()

    def odometry(self) -> Pose:
        return self.sim.odometry()

    @property
    def stalled(self) -> bool:
        """True when a wheel was blocked at any time during the last step."""
        return self._stalled

    @property
    def time_s(self) -> float:
        return self.sim.time_s

    def true_pose(self) -> Pose:
        return self.sim.true_pose()

    def kidnap(self, pose: Pose) -> None:
        self.sim.kidnap(pose)

    def close(self) -> None:
        if not self.sim.closed:
            self.sim.set_velocity(0.0, 0.0)
        self.sim.close()


# -- sim: URLs ------------------------------------------------------------------------------

_MODELS = {"sonar": SonarModel, "odometry": OdometryModel, "drive": DriveModel}


def _model_params() -> dict[str, tuple[str, str, type]]:
    """'sonar_sigma_m' -> ('sonar', 'sigma_m', float), for every field of every model."""
    out = {}
    for prefix, cls in _MODELS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            out[f"{prefix}_{f.name}"] = (prefix, f.name, hints[f.name])
    return out


_PARAMS = _model_params()
_TOP_PARAMS = {"seed": int, "step_duration_s": float, "start": Pose, "gui": bool, "noise": bool,
               "sonar": str, "surface": str}
#: the words the text-valued parameters take
_WORDS = {"sonar": tuple(PRESETS), "surface": tuple(SURFACES)}


def valid_params() -> list[str]:
    """Every query parameter (and keyword argument) a ``sim:`` URL accepts."""
    return [*_TOP_PARAMS, *_PARAMS]


def _parse(name: str, text: str) -> object:
    """A query parameter's value from its text, by the type of the knob it sets."""
    kind = _PARAMS[name][2] if name in _PARAMS else _TOP_PARAMS[name]
    word = text.strip().lower()
    if isinstance(kind, types.UnionType) and type(None) in kind.__args__:
        if word == "none":
            return None
        kind = next(k for k in kind.__args__ if k is not type(None))
    if name == "noise":
        if word not in ("on", "off"):
            raise ValueError("expected on or off")
        return word == "on"
    if name in _WORDS:
        if word not in _WORDS[name]:
            raise ValueError(f"expected one of {', '.join(_WORDS[name])}")
        return word
    if kind is bool:
        if word not in ("1", "true", "yes", "on", "0", "false", "no", "off"):
            raise ValueError("expected 1/0, true/false, yes/no or on/off")
        return word in ("1", "true", "yes", "on")
    if kind is Pose:
        return _parse_start(text)
    try:
        value = int(text) if kind is int else float(text)
    except ValueError:
        raise ValueError("expected an integer" if kind is int else "expected a number") from None
    if not math.isfinite(value):
        raise ValueError("expected a finite number")
    return value


def _parse_start(value) -> Pose:
    """A start pose from a Pose, a sequence of three numbers or the text 'x,y,theta'."""
    if isinstance(value, Pose):
        return value
    parts = value.split(",") if isinstance(value, str) else list(value)
    try:
        numbers = [float(v) for v in parts]
    except (TypeError, ValueError):
        numbers = []
    if len(numbers) != 3 or not all(math.isfinite(v) for v in numbers):
        raise ValueError("expected x,y,theta: three finite numbers")
    return Pose(*numbers)


def open_sim_url(url: str, **kwargs) -> SimRobot:
    """``sim:WORLD`` or ``sim:PATH[?seed=N&step_duration_s=S&sonar_sigma_m=...]`` -> SimRobot.

    WORLD is a built-in world's name, PATH a map file (.toml, .yaml, .map). Query parameters
    (see ``valid_params()``): seed, step_duration_s, start=x,y,theta, gui=1,
    sonar=realistic|gentle|ideal (the SonarModel preset to start from; realistic by default),
    surface=smooth|diffuse (what the walls are made of where the map file does not say: see
    ``load_map``), noise=off (the sonar model without its random part and perfect odometry,
    before any other knob), and any field of SonarModel, OdometryModel or DriveModel prefixed
    with sonar_, odometry_ or drive_ (set on top of the preset; specular_rad=none gives smooth
    walls their surface's own critical angle). Keyword arguments take the same names with
    Python values (``sonar`` also a whole SonarModel), plus ``odometry``, ``drive`` (whole
    models to start from), ``rng``, ``geometry`` and ``map`` (the Map that WORLD names, loaded
    with the URL's surface, from a caller that has it already: the file is then not read
    again, and the Map is taken as it is, not checked against WORLD). A knob given both in the URL and as a
    keyword is refused. ``robot=TYPE`` (a robot type's name, e.g. p3dx for both
    rings, or an ARIA .p file; a keyword may give a RobotType) sets the geometry: its sonars
    and radius.
    """
    scheme, rest = split_url(url)
    body, query = split_query(rest)
    if scheme != "sim":
        raise RobotURLError(f"{url!r} is not a sim: URL")
    if not body:
        raise RobotURLError(f"{url!r} names no world; expected sim:WORLD or sim:PATH")
    kind = query.pop("robot", None)
    if kind is not None or "robot" in kwargs:
        if (kind is not None and "robot" in kwargs) or "geometry" in kwargs:
            raise RobotURLError(f"{url!r}: give the robot type once, and not with a geometry")
        kind = kwargs.pop("robot", kind)
        try:
            kwargs["geometry"] = (kind if isinstance(kind, RobotType) else robot_type(kind)).geometry
        except MapError as exc:
            raise RobotURLError(f"{url!r}: {exc}") from None
    valid = valid_params()
    objects = {"odometry", "drive", "rng", "geometry", "map"}
    settings: dict[str, object] = {}
    for name, text in query.items():
        if name not in valid:
            raise RobotURLError(f"{url!r}: unknown parameter '{name}'; valid: {', '.join(valid)}")
        try:
            settings[name] = _parse(name, text)
        except ValueError as exc:
            raise RobotURLError(f"{url!r}: parameter {name}={text!r}: {exc}") from None
    for name, value in kwargs.items():
        if name not in valid and name not in objects:
            raise RobotURLError(f"open_robot({url!r}): unknown keyword '{name}'; valid: "
                                f"{', '.join([*valid, *sorted(objects)])}")
        if name in settings:
            raise RobotURLError(f"{url!r}: '{name}' given both in the URL ({query[name]}) and as a "
                                f"keyword ({value!r})")
        settings[name] = value
    noise = settings.pop("noise", True)
    sonar = settings.pop("sonar", "realistic")
    if isinstance(sonar, str):
        if sonar not in PRESETS:
            raise RobotURLError(f"{url!r}: sonar {sonar!r}: expected one of {', '.join(PRESETS)} "
                                "or a SonarModel")
        sonar = PRESETS[sonar]()
    models = {
        "sonar": sonar if noise else sonar.noiseless(),
        "odometry": settings.pop("odometry", OdometryModel() if noise else OdometryModel.perfect()),
        "drive": settings.pop("drive", DriveModel()),
    }
    changes: dict[str, dict[str, object]] = {prefix: {} for prefix in _MODELS}
    for name in [n for n in settings if n in _PARAMS]:
        prefix, field, _ = _PARAMS[name]
        changes[prefix][field] = settings.pop(name)
    try:
        for prefix, fields in changes.items():
            if fields:
                models[prefix] = dataclasses.replace(models[prefix], **fields)
        if "start" in settings:
            settings["start"] = _parse_start(settings["start"])
    except (SimError, ValueError) as exc:
        raise RobotURLError(f"{url!r}: {exc}") from None
    world, surface = settings.pop("map", None), settings.pop("surface", None)
    if world is None:
        world = load_map(body, surface=surface)
    elif not isinstance(world, Map):
        raise RobotURLError(f"open_robot({url!r}): map={world!r}: expected a Map")
    return SimRobot(world, **models, **settings)
