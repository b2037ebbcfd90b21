"""Loading maps: the project's TOML worlds, ROS map_server YAML + image, ARIA .map files."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import MapError
from .geometry import PIONEER_3DX
from .map import DEFAULT_SURFACE, SURFACES, Map, check_surface
from .pose import Pose
from .raster import _runs, boundary_edges, merge_cells_into_boxes

_TOML_FIELDS = ("name", "size", "start", "boxes", "segments", "surface")
_INLINE_FIELDS = ("at", "surface")


def builtin_worlds() -> list[str]:
    """Names of the worlds shipped with beliefbot, sorted."""
    folder = resources.files("beliefbot.maps") / "worlds"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_map(name_or_path: str | Path, *, surface: str | None = None) -> Map:
    """A built-in world by name, or a map file by path (.toml, .yaml/.yml, .map).

    ``surface``: what the walls are made of where the file gives no surface of its own: every
    wall of a ROS or ARIA map, and a world's default (its top-level ``surface``; boxes and
    segments that name their own keep it). None: the file's own default, else smooth.
    Every call reads and parses the file: a caller that needs the map again passes along the
    Map it has (a Map is immutable).
    """
    text = str(name_or_path)
    if surface is not None:
        check_surface(surface, "surface")
    if text in builtin_worlds() and not Path(text).exists():
        folder = resources.files("beliefbot.maps") / "worlds"
        with resources.as_file(folder / f"{text}.toml") as path:
            return load_toml_world(path, surface=surface)
    path = Path(text)
    if not path.exists():
        raise MapError(f"unknown world '{text}': not a built-in world "
                       f"({', '.join(builtin_worlds())}) and no such file")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return load_toml_world(path, surface=surface)
    if suffix in (".yaml", ".yml"):
        return load_map_server(path, surface=surface or DEFAULT_SURFACE)
    if suffix == ".map":
        return load_aria_map(path, surface=surface or DEFAULT_SURFACE)
    raise MapError(f"{path}: unknown map format '{suffix}'; expected .toml (a world), "
                   ".yaml (ROS map_server) or .map (ARIA)")


# -- TOML worlds ---------------------------------------------------------------------------


def _numbers(value, count: int, where: str) -> list[float]:
    if (not isinstance(value, list) or len(value) != count
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise MapError(f"{where}: expected a list of {count} numbers, got {value!r}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise MapError(f"{where}: expected finite numbers, got {value!r}")
    return out


def _number(value, where: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise MapError(f"{where}: expected a number, got {value!r}")
    return float(value)


def load_toml_world(path: str | Path, *, surface: str | None = None) -> Map:
    """A world file in the schema of DESIGN.md; every field is checked and named on error.

    A box or segment is a list [x0, y0, x1, y1] or an inline table ``{ at = [x0, y0, x1, y1],
    surface = "diffuse" }``. ``surface`` replaces the file's top-level ``surface`` (the default
    of every wall, the outer walls included); None keeps it (smooth if the file has none).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MapError(f"{path}: cannot read world file ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - set(_TOML_FIELDS))
    if unknown:
        raise MapError(f"{path}: unknown field '{unknown[0]}'; expected {', '.join(_TOML_FIELDS)}")
    for key in ("size", "start"):
        if key not in data:
            raise MapError(f"{path}: missing field '{key}'")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise MapError(f"{path}: field 'name': expected a non-empty string, got {name!r}")
    width, height = _numbers(data["size"], 2, f"{path}: field 'size'")
    if width <= 0 or height <= 0:
        raise MapError(f"{path}: field 'size': expected positive width and height, got {data['size']!r}")
    start = Pose(*_numbers(data["start"], 3, f"{path}: field 'start'"))
    default = check_surface(data.get("surface", DEFAULT_SURFACE), f"{path}: field 'surface'")
    if surface is not None:
        default = check_surface(surface, "surface")

    def rects(key: str) -> tuple[np.ndarray, tuple[str, ...]]:
        value = data.get(key, [])
        if not isinstance(value, list):
            raise MapError(f"{path}: field '{key}': expected a list of [x0, y0, x1, y1], got {value!r}")
        out, surfaces = [], []
        for i, item in enumerate(value):
            where = f"{path}: field '{key}[{i}]'"
            own = None
            if isinstance(item, dict):
                unknown = sorted(set(item) - set(_INLINE_FIELDS))
                if unknown or "at" not in item:
                    raise MapError(f"{where}: expected {{ at = [x0, y0, x1, y1], surface = "
                                   f"\"{'|'.join(SURFACES)}\" }}, got {item!r}")
                own = check_surface(item.get("surface", default), where)
                item = item["at"]
            x0, y0, x1, y1 = _numbers(item, 4, where)
            for x, y in ((x0, y0), (x1, y1)):
                if not (0.0 <= x <= width and 0.0 <= y <= height):
                    raise MapError(f"{where}: point ({x}, {y}) is outside the world's size "
                                   f"[0, {width}] x [0, {height}]")
            if key == "boxes" and not (x0 < x1 and y0 < y1):
                raise MapError(f"{where}: expected x0 < x1 and y0 < y1, got {item!r}")
            if key == "segments" and (x0, y0) == (x1, y1):
                raise MapError(f"{where}: segment has zero length")
            out.append((x0, y0, x1, y1))
            surfaces.append(own or default)
        return np.array(out, dtype=np.float64).reshape(-1, 4), tuple(surfaces)

    boxes, box_surfaces = rects("boxes")
    segments, segment_surfaces = rects("segments")
    world = Map(name=name, bounds=(0.0, 0.0, width, height), start=start, boxes=boxes,
                segments=segments, source=str(path), surface=default, box_surfaces=box_surfaces,
                segment_surfaces=segment_surfaces)
    _check_start(world, f"{path}: field 'start'")
    return world


def _check_start(world: Map, where: str) -> None:
    point = np.array([[world.start.x, world.start.y]])
    if not world.inside_bounds(point)[0]:
        raise MapError(f"{where}: start ({world.start.x}, {world.start.y}) is outside the map's bounds")
    if not world.can_hold(point, PIONEER_3DX.radius)[0]:
        clearance = float(world.clearance(point)[0])
        what = "inside a box" if clearance == 0.0 else f"{clearance:.3f} m from a wall"
        raise MapError(f"{where}: start ({world.start.x}, {world.start.y}) is {what}; the robot "
                       f"needs {PIONEER_3DX.radius} m of clearance")


# -- rasters -------------------------------------------------------------------------------


def map_from_raster(name: str, occupied: np.ndarray, origin: tuple[float, float], resolution: float,
                    start: Pose | None, source: str | None = None, *,
                    surface: str = DEFAULT_SURFACE, outline: bool = True,
                    unknown: np.ndarray | None = None) -> Map:
    """A Map from an occupancy raster (nx, ny) [ix, iy]: merged boxes, boundary walls, every one
    of ``surface``.

    ``outline``: walls along the raster's edge too (a room closed by its bounds); False: only
    the borders of occupied cells are walls, so a ray leaving the raster through free cells
    hears nothing. ``unknown`` (nx, ny) bool: cells nothing is known of, solid for the robot
    (boxes, where no pose is allowed) but silent to a sonar; their border with the free cells
    is a keep-out line. Without a start pose, the free cell farthest from any obstacle (or
    unknown cell) is used, facing east.
    """
    ox, oy = origin
    nx, ny = occupied.shape
    unknown = np.zeros_like(occupied, dtype=bool) if unknown is None else (np.asarray(unknown, dtype=bool)
                                                                           & ~occupied)
    solid = occupied | unknown
    boxes = np.array([(ox + i0 * resolution, oy + j0 * resolution, ox + i1 * resolution, oy + j1 * resolution)
                      for i0, j0, i1, j1 in merge_cells_into_boxes(solid)], dtype=np.float64).reshape(-1, 4)
    xmax, ymax = ox + nx * resolution, oy + ny * resolution
    corners = np.array([[ox, oy, xmax, oy], [xmax, oy, xmax, ymax], [xmax, ymax, ox, ymax], [ox, ymax, ox, oy]])
    shift = [ox, oy, ox, oy]
    inner = np.array(boundary_edges(occupied), dtype=np.float64).reshape(-1, 4) * resolution + shift
    # the border of the unknown cells with the free ones: the edges of (unknown) against (free)
    # are those of the solid cells' border that are not occupied cells' border
    keep_out = np.zeros((0, 4))
    if unknown.any():
        keep_out = np.array(_edges_between(unknown, ~solid), dtype=np.float64).reshape(-1, 4) * resolution + shift
    if start is None:
        start = _roomiest_cell(solid, origin, resolution)
    return Map(name=name, bounds=(ox, oy, xmax, ymax), start=start, boxes=boxes,
               walls=np.concatenate([corners, inner]) if outline else inner, source=source, surface=surface,
               keep_out=keep_out)


def _edges_between(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, int, int]]:
    """The cell borders with an ``a`` cell on one side and a ``b`` cell on the other, merged
    into straight runs, in cell-corner units (as ``boundary_edges``)."""
    nx, ny = a.shape
    edges: list[tuple[int, int, int, int]] = []
    for j in range(1, ny):
        across = (a[:, j - 1] & b[:, j]) | (b[:, j - 1] & a[:, j])
        starts, ends = _runs(across)
        edges.extend((int(s), j, int(e), j) for s, e in zip(starts, ends))
    for i in range(1, nx):
        across = (a[i - 1, :] & b[i, :]) | (b[i - 1, :] & a[i, :])
        starts, ends = _runs(across)
        edges.extend((i, int(s), i, int(e)) for s, e in zip(starts, ends))
    return edges


def _roomiest_cell(occupied: np.ndarray, origin, resolution: float) -> Pose:
    import cv2

    free = np.pad(~occupied, 1, constant_values=False).astype(np.uint8)
    if not free.any():
        raise MapError("map has no free cell to start in")
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return Pose(origin[0] + (i - 0.5) * resolution, origin[1] + (j - 0.5) * resolution, 0.0)


def load_map_server(path: str | Path, *, surface: str = DEFAULT_SURFACE) -> Map:
    """A ROS map_server map: the YAML (image, resolution, origin, thresholds, negate, mode).

    Occupied cells are walls. Unknown cells (between free_thresh and occupied_thresh) are
    where the robot may not go (solid boxes for the filter, keep-out lines along their border
    for the wanderer) but not walls: a map leaves unknown what its sensor never saw, open
    doorways and the space past its range among it, so a sonar's ray goes on through them; the
    image's edge is no wall either. An optional ``start: [x, y, theta]`` key, ignored by ROS, sets the start pose.
    An occupancy image says nothing of what the walls are made of: all are ``surface``.
    """
    import cv2
    import yaml

    path = Path(path)
    check_surface(surface, f"{path}: surface")
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MapError(f"{path}: cannot read map file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise MapError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise MapError(f"{path}: expected a map_server YAML mapping, got {type(meta).__name__}")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError(f"{path}: missing field '{key}'")
    resolution = meta["resolution"]
    if not isinstance(resolution, (int, float)) or isinstance(resolution, bool) or not resolution > 0:
        raise MapError(f"{path}: field 'resolution': expected a positive number of metres per pixel, "
                       f"got {resolution!r}")
    ox, oy, yaw = _numbers(meta["origin"], 3, f"{path}: field 'origin'")
    if abs(yaw) > 1e-9:
        raise MapError(f"{path}: field 'origin': a rotated map (yaw {yaw}) is not supported; expected yaw 0")
    occupied_thresh = _number(meta.get("occupied_thresh", 0.65), f"{path}: field 'occupied_thresh'")
    free_thresh = _number(meta.get("free_thresh", 0.196), f"{path}: field 'free_thresh'")
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise MapError(f"{path}: fields 'free_thresh' {free_thresh} and 'occupied_thresh' "
                       f"{occupied_thresh}: expected 0 <= free_thresh <= occupied_thresh <= 1")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise MapError(f"{path}: field 'mode': '{mode}' is not supported; expected trinary or scale")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"{path}: field 'negate': expected 0 or 1, got {negate!r}")
    image_path = (path.parent / str(meta["image"])).resolve()
    if not image_path.is_file():
        raise MapError(f"{path}: field 'image': no such file {image_path}")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise MapError(f"{path}: field 'image': cannot decode {image_path} as an image")
    value = image.astype(np.float64) / float(np.iinfo(image.dtype).max if image.dtype.kind == "u" else 255)
    if value.ndim == 3:
        value = value[..., :3].mean(axis=2)
    occupancy = value if negate else 1.0 - value
    def cells(mask: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(mask[::-1].T)  # image rows run top-down; [ix, iy] runs up

    free = occupancy < free_thresh
    occupied = cells(occupancy > occupied_thresh)
    unknown = cells(~free) & ~occupied
    start = None
    if "start" in meta:
        start = Pose(*_numbers(meta["start"], 3, f"{path}: field 'start'"))
    world = map_from_raster(str(meta.get("name", path.stem)), occupied, (ox, oy), float(resolution),
                            start, source=str(path), surface=surface, outline=False, unknown=unknown)
    if start is not None:
        _check_start(world, f"{path}: field 'start'")
    return world


# -- ARIA .map -----------------------------------------------------------------------------


def load_aria_map(path: str | Path, *, resolution_m: float | None = None,
                  surface: str = DEFAULT_SURFACE) -> Map:
    """An ARIA .map: LINES become walls, DATA points occupied cells, RobotHome the start.

    The walls are only those the map draws: nothing closes its bounds, so a doorway the map
    leaves open is open to a sonar and to the simulated robot alike. ``Cairn: ForbiddenLine X
    Y TH "DESC" ICON "NAME" X1 Y1 X2 Y2`` lines and ``ForbiddenArea`` rectangles (corners X1 Y1,
    X2 Y2, turned by TH degrees about X Y) are keep-out lines (a ForbiddenArea its four edges,
    and a keep-out area): no sonar hears them, the wanderer avoids them (ARIA feeds them to
    obstacle avoidance as virtual readings, ArForbiddenRangeDevice). DATA points are rasterised at the header's Resolution (millimetres; 100 mm if absent)
    unless ``resolution_m`` is given. Coordinates are millimetres and headings degrees. A map
    says nothing of what its walls are made of: all are ``surface``.
    """
    path = Path(path)
    check_surface(surface, f"{path}: surface")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise MapError(f"{path}: cannot read map file ({exc.strerror})") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != "2D-Map":
        raise MapError(f"{path}: not an ARIA map; expected the first line '2D-Map'")
    header: dict[str, str] = {}
    home = None
    forbidden_lines: list[list[float]] = []
    forbidden_areas: list[np.ndarray] = []
    section = None
    line_rows: list[str] = []
    data_start = None
    for number, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if line == "LINES":
            section = "lines"
            continue
        if line == "DATA":
            data_start = number  # everything after is points
            break
        if section == "lines":
            if line:
                line_rows.append((number, line))
            continue
        if ":" in line:
            key, _, rest = line.partition(":")
            if key == "Cairn" and rest.split()[:1] == ["RobotHome"]:
                parts = rest.split()
                try:
                    home = Pose(float(parts[1]) / 1000, float(parts[2]) / 1000, math.radians(float(parts[3])))
                except (IndexError, ValueError):
                    raise MapError(f"{path}: line {number}: expected 'Cairn: RobotHome X Y TH ...'") from None
            elif key == "Cairn" and rest.split()[:1] in (["ForbiddenLine"], ["ForbiddenArea"]):
                kind, at, corners = _forbidden(rest, path, number)
                if kind == "ForbiddenLine":
                    forbidden_lines.append(list(corners.ravel()))
                else:
                    (x1, y1), (x2, y2) = corners
                    square = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]])
                    c, s_ = math.cos(at.theta), math.sin(at.theta)
                    turned = (square - [at.x, at.y]) @ np.array([[c, s_], [-s_, c]]) + [at.x, at.y]
                    forbidden_areas.append(turned)
            else:
                header.setdefault(key, rest.strip())
    segments = np.zeros((0, 4))
    if line_rows:
        try:
            segments = np.array([[float(v) for v in row.split()[:4]] for _, row in line_rows]) / 1000.0
        except ValueError:
            bad = next(n for n, row in line_rows if not _is_numbers(row, 4))
            raise MapError(f"{path}: line {bad}: expected 'x1 y1 x2 y2' in millimetres") from None
        if segments.shape[1] != 4:
            bad = next(n for n, row in line_rows if not _is_numbers(row, 4))
            raise MapError(f"{path}: line {bad}: expected 'x1 y1 x2 y2' in millimetres")
    points = np.zeros((0, 2))
    if data_start is not None:
        body = "\n".join(lines[data_start:])
        try:
            values = np.array(body.split(), dtype=np.float64)
        except ValueError:
            raise MapError(f"{path}: DATA section: expected 'x y' points in millimetres") from None
        if values.size % 2:
            raise MapError(f"{path}: DATA section: odd number of coordinates; expected 'x y' pairs")
        points = values.reshape(-1, 2) / 1000.0
    if resolution_m is None:
        try:
            resolution_m = float(header.get("Resolution", "100")) / 1000.0
        except ValueError:
            raise MapError(f"{path}: header 'Resolution': expected millimetres, got "
                           f"{header['Resolution']!r}") from None
    if not resolution_m > 0:
        raise MapError(f"{path}: resolution {resolution_m} m must be positive")
    extent = [segments[:, 0:2], segments[:, 2:4], points]
    for key in ("MinPos", "MaxPos", "LineMinPos", "LineMaxPos"):
        if key in header and _is_numbers(header[key], 2):
            extent.append(np.array([[float(v) for v in header[key].split()[:2]]]) / 1000.0)
    allpts = np.concatenate(extent)
    if len(allpts) == 0:
        raise MapError(f"{path}: map has neither LINES nor DATA")
    xmin, ymin = allpts.min(axis=0)
    xmax, ymax = allpts.max(axis=0)
    if not (xmax > xmin and ymax > ymin):
        raise MapError(f"{path}: its lines and points span {xmax - xmin:g} x {ymax - ymin:g} m; "
                       "expected a map with some area")
    if len(points):
        # one cell of margin, so that points on the bounds still have free space beside them
        xmin, ymin = xmin - resolution_m, ymin - resolution_m
        nx = math.ceil((xmax - xmin) / resolution_m) + 1
        ny = math.ceil((ymax - ymin) / resolution_m) + 1
        occupied = np.zeros((nx, ny), dtype=bool)
        ix = ((points[:, 0] - xmin) / resolution_m).astype(np.int64)
        iy = ((points[:, 1] - ymin) / resolution_m).astype(np.int64)
        occupied[ix, iy] = True
        raster = map_from_raster(path.stem, occupied, (xmin, ymin), resolution_m, home or Pose(
            (xmin + xmax) / 2, (ymin + ymax) / 2, 0.0), outline=False)
        bounds, boxes, walls = raster.bounds, raster.boxes, np.concatenate([raster.walls, segments])
    else:
        bounds, boxes, walls = (xmin, ymin, xmax, ymax), np.zeros((0, 4)), segments
    areas = np.array(forbidden_areas, dtype=np.float64).reshape(-1, 4, 2)
    area_edges = np.concatenate([areas, np.roll(areas, -1, axis=1)], axis=2).reshape(-1, 4)
    world = Map(name=path.stem, bounds=bounds,
                start=home or Pose((bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2, 0.0),
                boxes=boxes, segments=segments, walls=walls, source=str(path), surface=surface,
                keep_out=np.concatenate([np.array(forbidden_lines, dtype=np.float64).reshape(-1, 4), area_edges]),
                keep_out_areas=areas)
    if not world.inside_bounds(np.array([[world.start.x, world.start.y]]))[0]:
        raise MapError(f"{path}: RobotHome ({world.start.x}, {world.start.y}) m is outside the map")
    return world


def _forbidden(rest: str, path: Path, number: int) -> tuple[str, Pose, np.ndarray]:
    """A ForbiddenLine or ForbiddenArea Cairn (the text after 'Cairn:'): its kind, its pose
    (metres, radians) and its two corners, ndarray (2, 2) metres."""
    import shlex

    try:
        parts = shlex.split(rest)
        kind = parts[0]
        x, y, th = (float(v) for v in parts[1:4])
        corners = np.array([float(v) for v in parts[7:11]]).reshape(2, 2) / 1000.0
    except (ValueError, IndexError):
        raise MapError(f"{path}: line {number}: expected 'Cairn: {rest.split()[0]} X Y TH \"DESC\" ICON "
                       "\"NAME\" X1 Y1 X2 Y2' (millimetres, degrees)") from None
    return kind, Pose(x / 1000.0, y / 1000.0, math.radians(th)), corners


def _is_numbers(text: str, count: int) -> bool:
    parts = text.split()
    if len(parts) < count:
        return False
    try:
        [float(p) for p in parts[:count]]
    except ValueError:
        return False
    return True
