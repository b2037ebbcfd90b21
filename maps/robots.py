"""Robot types: ARIA's robot parameter files (``<subclass>.p``) read into a geometry and the
protocol's conversion factors.

A ``.p`` file is INI-like: ``Name value ; comment`` lines under ``[Section]`` headers. The
lines read here are ``Class``, ``Subclass``, ``RobotRadius``, the five conversion factors
(``DistConvFactor``, ``AngleConvFactor``, ``VelConvFactor``, ``RangeConvFactor``,
``DiffConvFactor``), ``MaxVelocity``, ``MaxRVelocity``, ``SonarNum`` and one ``SonarUnit i x y
heading`` line per sonar (mm, degrees; x forward, y left); the rest is ARIA's business and
skipped. The built-in types are such files, shipped in ``maps/params/``; one more is derived:
``p3dx-front``, the lab's robot, a p3dx whose geometry is ``PIONEER_3DX`` (its front ring of 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from .errors import MapError
from .geometry import PIONEER_3DX, RobotGeometry
from .pose import Pose

#: sonar range limits of every Pioneer-class ring [m]: ARIA reads 5000 mm as "no echo"
SONAR_MIN_RANGE_M = 0.10
SONAR_MAX_RANGE_M = 5.0
#: sonars per ring (a "bank" of the firmware): rings fire side by side, 8 sonars each at most
SONARS_PER_RING = 8
#: the lab's robot: a p3dx heard through its front ring only
LAB_TYPE = "p3dx-front"

_REQUIRED = ("RobotRadius", "DistConvFactor", "AngleConvFactor", "RangeConvFactor", "DiffConvFactor")
# optional lines and the value taken when a file leaves them out (ARIA's p3dx values)
_OPTIONAL = {"VelConvFactor": 1.0, "MaxVelocity": 2200.0, "MaxRVelocity": 500.0}
_SONAR_FORM = "SonarUnit INDEX X_MM Y_MM HEADING_DEG"


@dataclass(frozen=True)
class RobotType:
    """One robot model: its body and sonars, and how its P2OS packets count.

    name: the type's name ("p3dx", or a .p file's stem). robot_class, subclass: the SYNC2
    reply's class and subclass strings ("Pioneer", "p3dx"). geometry: sonar mountings in ring
    order, radius and range limits (SI). dist_conv_mm: DistConvFactor, mm per position unit.
    angle_conv_rad: AngleConvFactor, rad per heading unit. vel_conv: VelConvFactor, mm/s per
    wheel-speed unit. range_conv_mm: RangeConvFactor, mm per sonar unit. diff_conv:
    DiffConvFactor, turn rate [rad/s] = (right - left) wheel speed [mm/s] / 2 x diff_conv.
    max_velocity_mps, max_rot_velocity_radps: the firmware's top speeds (MaxVelocity,
    MaxRVelocity). source: the file it came from.
    """

    name: str
    robot_class: str
    subclass: str
    geometry: RobotGeometry
    dist_conv_mm: float
    angle_conv_rad: float
    vel_conv: float
    range_conv_mm: float
    diff_conv: float
    max_velocity_mps: float
    max_rot_velocity_radps: float
    source: str = ""

    @property
    def n_sonars(self) -> int:
        return self.geometry.n_sonars

    @property
    def track_width_m(self) -> float:
        """The wheel separation ARIA assumes: 2 / DiffConvFactor mm (p3dx: 357 mm)."""
        return 2.0 / self.diff_conv / 1000.0

    @property
    def n_rings(self) -> int:
        """Rings of up to 8 sonars (the CONFIGpac's front and rear sonar boards)."""
        return -(-self.n_sonars // SONARS_PER_RING)


def robot_types() -> list[str]:
    """Names of the built-in robot types, sorted."""
    folder = resources.files("beliefbot.maps") / "params"
    return sorted([Path(f.name).stem for f in folder.iterdir() if f.name.endswith(".p")] + [LAB_TYPE])


def robot_type(name_or_path: str | Path) -> RobotType:
    """A built-in type by name (``robot_types()``), or any ARIA ``.p`` file by path."""
    text = str(name_or_path)
    if text == LAB_TYPE:
        return replace(robot_type("p3dx"), name=LAB_TYPE, geometry=PIONEER_3DX)
    if text in robot_types() and not Path(text).exists():
        resource = resources.files("beliefbot.maps") / "params" / f"{text}.p"
        return parse_params(resource.read_text(encoding="utf-8"), name=text, source=f"{text}.p")
    path = Path(text)
    if not path.is_file():
        raise MapError(f"unknown robot type {text!r}; expected one of {', '.join(robot_types())} "
                       "or an ARIA .p parameter file")
    try:
        content = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise MapError(f"{path}: cannot read ({exc.strerror})") from None
    return parse_params(content, name=path.stem, source=str(path))


def _number(value: str, where: str, key: str) -> float:
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        raise MapError(f"{where}: {key} {value!r}: expected a number")
    return number


def parse_params(text: str, *, name: str, source: str) -> RobotType:
    """A RobotType from the text of a .p file; ``source`` names it in errors."""
    values: dict[str, tuple[str, str]] = {}   # lower-case key -> (value, where)
    sonars: dict[int, tuple[Pose, str]] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split(";", 1)[0].strip()
        if not line or line.startswith("["):
            continue
        key, value = (line.split(None, 1) + [""])[:2]
        where = f"{source}: line {number}"
        if key.lower() == "sonarunit":
            fields = value.split()
            try:
                index = int(fields[0])
                x, y, heading = (float(v) for v in fields[1:4])
            except (IndexError, ValueError):
                index, x = -1, math.nan
            if index < 0 or not all(math.isfinite(v) for v in (x, y, heading)):
                raise MapError(f"{where}: {raw.strip()!r}: expected {_SONAR_FORM}")
            if index in sonars:
                raise MapError(f"{where}: SonarUnit {index} given twice (first at {sonars[index][1]})")
            sonars[index] = (Pose(x / 1000.0, y / 1000.0, math.radians(heading)), where)
        else:
            values[key.lower()] = (value, where)

    def get(key: str) -> float:
        if key.lower() not in values:
            if key in _OPTIONAL:
                return _OPTIONAL[key]
            raise MapError(f"{source}: no {key} line; a robot parameter file needs "
                           f"{', '.join(_REQUIRED)} and its SonarUnit lines")
        value, where = values[key.lower()]
        number = _number(value, where, key)
        if number <= 0:
            raise MapError(f"{where}: {key} {value}: expected a positive number")
        return number

    factors = {key: get(key) for key in (*_REQUIRED, *_OPTIONAL)}
    if not sonars:
        raise MapError(f"{source}: no SonarUnit lines; expected one '{_SONAR_FORM}' per sonar")
    if sorted(sonars) != list(range(len(sonars))):
        raise MapError(f"{source}: SonarUnit indices {sorted(sonars)}; expected 0 to {len(sonars) - 1}, "
                       "each once")
    if "sonarnum" in values:
        count, where = values["sonarnum"]
        if _number(count, where, "SonarNum") != len(sonars):
            raise MapError(f"{where}: SonarNum {count}, but the file has {len(sonars)} SonarUnit lines")
    geometry = RobotGeometry(
        name=name, sonars=tuple(sonars[i][0] for i in range(len(sonars))),
        radius=factors["RobotRadius"] / 1000.0, min_range=SONAR_MIN_RANGE_M,
        max_range=SONAR_MAX_RANGE_M)
    subclass = values.get("subclass", (name, ""))[0]
    return RobotType(
        name=name, robot_class=values.get("class", ("Pioneer", ""))[0], subclass=subclass,
        geometry=geometry, dist_conv_mm=factors["DistConvFactor"],
        angle_conv_rad=factors["AngleConvFactor"], vel_conv=factors["VelConvFactor"],
        range_conv_mm=factors["RangeConvFactor"], diff_conv=factors["DiffConvFactor"],
        max_velocity_mps=factors["MaxVelocity"] / 1000.0,
        max_rot_velocity_radps=math.radians(factors["MaxRVelocity"]), source=source)
