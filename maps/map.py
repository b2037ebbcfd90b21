"""The map of a known room: bounds, solid boxes, thin walls, a start pose, and rasters of it."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np

from .errors import MapError
from .pose import Pose

_EPS = 1e-9


@dataclass(frozen=True)
class OccupancyGrid:
    """A raster over a map's bounds.

    occupied: ndarray shape (nx, ny), bool, indexed [ix, iy]; cell (ix, iy) covers
    x in [origin_x + ix*resolution, origin_x + (ix+1)*resolution), likewise y.
    """

    occupied: np.ndarray
    origin: tuple[float, float]
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates: xs shape (nx,), ys shape (ny,), metres."""
        nx, ny = self.occupied.shape
        xs = self.origin[0] + (np.arange(nx) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(ny) + 0.5) * self.resolution
        return xs, ys

    def to_image(self) -> np.ndarray:
        """As an image, shape (ny, nx), uint8, 255 = occupied, row 0 at the top (largest y)."""
        return np.ascontiguousarray(self.occupied.T[::-1]).astype(np.uint8) * 255


@dataclass(frozen=True)
class Surface:
    """What a wall is made of, as a sonar hears it.

    critical_angle_rad: a sound ray meeting the wall within this angle of the wall's normal
      echoes straight back; past it the wall is a mirror (specular reflection) and the sound
      travels on. None: the wall scatters sound back at any angle (diffuse).
    """

    name: str
    critical_angle_rad: float | None

    @property
    def specular(self) -> bool:
        return self.critical_angle_rad is not None


#: The surfaces a map may name. ``smooth``: painted walls, doors, glass; at 50 kHz (7 mm
#: wavelength) their roughness is far below a wavelength, so they reflect mirror-wise; the
#: 15 degrees of critical angle stand for the little they scatter (with the cone's own half
#: width of about 12 degrees, a ring sees a painted wall up to some 27 degrees from its normal,
#: inside the 20-45 degrees reported for Polaroid rings). ``diffuse``: bubble wrap, brick,
#: shelves full of things, rough at the wavelength's scale: an echo at any angle.
SURFACES: dict[str, Surface] = {
    "smooth": Surface("smooth", math.radians(15.0)),
    "diffuse": Surface("diffuse", None),
}
#: what a wall is made of when nothing says otherwise
DEFAULT_SURFACE = "smooth"


def check_surface(name, where: str) -> str:
    """``name`` if it names a surface, else a MapError naming ``where`` and the allowed names."""
    if not isinstance(name, str) or name not in SURFACES:
        raise MapError(f"{where}: unknown surface {name!r}; expected one of {', '.join(SURFACES)}")
    return name


def _surfaces(values, count: int, default: str, what: str) -> tuple[str, ...]:
    if values is None:
        return (default,) * count
    out = tuple(values)
    if len(out) != count:
        raise MapError(f"{what}: {len(out)} surfaces for {count} of them")
    for i, name in enumerate(out):
        check_surface(name, f"{what}[{i}]")
    return out


def _as_rects(values, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1, 4)
    if not np.all(np.isfinite(arr)):
        raise MapError(f"{what}: coordinates must be finite")
    return arr


def _box_edges(boxes: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = boxes.T
    return np.concatenate([
        np.stack([x0, y0, x1, y0], axis=1),
        np.stack([x1, y0, x1, y1], axis=1),
        np.stack([x1, y1, x0, y1], axis=1),
        np.stack([x0, y1, x0, y0], axis=1),
    ])


@dataclass(frozen=True, eq=False)
class Map:
    """A known room in world coordinates (metres).

    bounds: (xmin, ymin, xmax, ymax); everything outside is solid.
    boxes: ndarray shape (B, 4), float64, solid rectangles [x0, y0, x1, y1], x0 < x1, y0 < y1.
    segments: ndarray shape (S, 4), float64, zero-thickness walls [x0, y0, x1, y1].
    walls: ndarray shape (W, 4), float64, every segment a ray can hit: the four bounds edges,
    the boxes' edges and the segments, unless a loader gives a leaner equivalent set (a raster
    map gives only the edges between occupied and free cells).
    surface: the name of what the walls are made of (a key of SURFACES): the outer walls', and
      every box's and segment's that is not given its own.
    box_surfaces, segment_surfaces: one surface name per box / segment (None: all ``surface``).
    wall_surfaces: one surface name per wall, aligned with ``walls``: derived from the above
      when the walls are (outline, then the boxes' edges, then the segments); given with
      explicit walls (None: all ``surface``).
    keep_out: ndarray shape (K, 4), float64, lines the robot may not cross that no sonar hears
      (ARIA's ForbiddenLines and the edges of its ForbiddenAreas, the border between a ROS
      map's free and unknown cells): not walls, so neither the expected ranges nor the
      simulator see them; the wanderer avoids them (``behaviors.wander.KeepOutRanges``), as it
      avoids the bounds.
    keep_out_areas: ndarray shape (A, 4, 2), float64, the corners (x, y) in order of each
      forbidden area; ``allowed`` is False inside one.

    The walls are what a sonar hears; where the robot may go is inside the bounds, outside the
    boxes and the keep-out areas, and on its side of the keep-out lines.
    """

    name: str
    bounds: tuple[float, float, float, float]
    start: Pose
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    walls: np.ndarray | None = None
    source: str | None = None
    surface: str = DEFAULT_SURFACE
    box_surfaces: tuple[str, ...] | None = None
    segment_surfaces: tuple[str, ...] | None = None
    wall_surfaces: tuple[str, ...] | None = None
    keep_out: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    keep_out_areas: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 2)))

    def __post_init__(self) -> None:
        xmin, ymin, xmax, ymax = (float(v) for v in self.bounds)
        if not (xmax > xmin and ymax > ymin):
            raise MapError(f"{self.source or self.name}: bounds ({xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}) "
                           "enclose no area; expected xmin < xmax and ymin < ymax")
        object.__setattr__(self, "bounds", (xmin, ymin, xmax, ymax))
        boxes = _as_rects(self.boxes, f"{self.name}: boxes")
        segments = _as_rects(self.segments, f"{self.name}: segments")
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "segments", segments)
        what = self.source or self.name
        default = check_surface(self.surface, f"{what}: surface")
        box_surfaces = _surfaces(self.box_surfaces, len(boxes), default, f"{what}: box surfaces")
        segment_surfaces = _surfaces(self.segment_surfaces, len(segments), default,
                                     f"{what}: segment surfaces")
        if self.walls is None:
            outline = np.array([
                [xmin, ymin, xmax, ymin], [xmax, ymin, xmax, ymax],
                [xmax, ymax, xmin, ymax], [xmin, ymax, xmin, ymin],
            ])
            walls = np.concatenate([outline, _box_edges(boxes), segments])
            if self.wall_surfaces is not None:
                raise MapError(f"{what}: wall_surfaces given without walls; they are derived")
            # _box_edges lists every box's bottom edge, then every right edge, and so on
            wall_surfaces = (default,) * 4 + box_surfaces * 4 + segment_surfaces
        else:
            walls = _as_rects(self.walls, f"{self.name}: walls")
            wall_surfaces = _surfaces(self.wall_surfaces, len(walls), default, f"{what}: wall surfaces")
        keep_out = _as_rects(self.keep_out, f"{self.name}: keep_out")
        areas = np.asarray(self.keep_out_areas, dtype=np.float64).reshape(-1, 4, 2)
        if not np.all(np.isfinite(areas)):
            raise MapError(f"{self.name}: keep_out_areas: coordinates must be finite")
        object.__setattr__(self, "keep_out", keep_out)
        object.__setattr__(self, "keep_out_areas", areas)
        for arr in (boxes, segments, walls, keep_out, areas):
            arr.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "box_surfaces", box_surfaces)
        object.__setattr__(self, "segment_surfaces", segment_surfaces)
        object.__setattr__(self, "wall_surfaces", wall_surfaces)

    @property
    def width(self) -> float:
        return self.bounds[2] - self.bounds[0]

    @property
    def height(self) -> float:
        return self.bounds[3] - self.bounds[1]

    @cached_property
    def content_hash(self) -> str:
        """A hex digest of what a sonar hears: the geometry (bounds, boxes, segments, walls) and
        what each wall is made of; not the name, and not the start pose, which decides nothing a
        sonar sees (moving it keeps caches and logs valid). Surfaces count: the same room in
        bubble wrap and in paint gives other readings, so a log from one is not the other's."""
        h = hashlib.sha256()
        for part in (np.array(self.bounds), self.boxes, self.segments, self.walls):
            h.update(np.round(np.asarray(part, dtype=np.float64), 6).tobytes())
            h.update(b"|")
        h.update(",".join(self.wall_surfaces).encode())
        return h.hexdigest()[:16]

    # -- geometry queries ------------------------------------------------------------------

    def inside_bounds(self, points: np.ndarray) -> np.ndarray:
        """points shape (N, 2) metres -> bool (N,), True strictly inside the bounds."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        xmin, ymin, xmax, ymax = self.bounds
        return (p[:, 0] > xmin) & (p[:, 0] < xmax) & (p[:, 1] > ymin) & (p[:, 1] < ymax)

    def inside_boxes(self, points: np.ndarray) -> np.ndarray:
        """points shape (N, 2) metres -> bool (N,), True inside (or on) any solid box."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        inside = np.zeros(len(p), dtype=bool)
        for x0, y0, x1, y1 in self.boxes:
            inside |= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        return inside

    @cached_property
    def bounds_walled(self) -> bool:
        """Whether walls run the whole length of the four bounds edges (a TOML world's implied
        outer walls, or a building that draws its own): the robot cannot leave the map then.
        Walls on an edge's line, within 1 mm, count; gaps up to 1 mm between them are closed."""
        xmin, ymin, xmax, ymax = self.bounds
        w = self.walls
        for axis, at, lo, hi in ((1, ymin, xmin, xmax), (1, ymax, xmin, xmax), (0, xmin, ymin, ymax),
                                 (0, xmax, ymin, ymax)):
            on = (np.abs(w[:, axis] - at) < 1e-3) & (np.abs(w[:, axis + 2] - at) < 1e-3)
            other = 1 - axis
            spans = np.stack([np.minimum(w[on, other], w[on, other + 2]),
                              np.maximum(w[on, other], w[on, other + 2])], axis=1)
            spans = spans[np.argsort(spans[:, 0], kind="stable")]
            reach = lo
            for a, b in spans:
                if a > reach + 1e-3:
                    break
                reach = max(reach, b)
            if reach < hi - 1e-3:
                return False
        return True

    def allowed(self, points: np.ndarray) -> np.ndarray:
        """points shape (N, 2) metres -> bool (N,): where the robot may be, strictly inside the
        bounds, outside every box and every keep-out area (the keep-out lines are crossed, not
        stood in: ``keep_out_clearance`` measures them)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        ok = self.inside_bounds(p) & ~self.inside_boxes(p)
        for corners in self.keep_out_areas:
            ok &= ~_inside_polygon(p, corners)
        return ok

    def keep_out_clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest keep-out line, metres, shape (N,), float64
        (inf without any)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        best = np.empty(len(p))
        _nearest_wall(p, np.ascontiguousarray(self.keep_out, dtype=np.float64), best)
        return best

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest wall, metres, shape (N,), float64.

        0 for points inside a box or outside the bounds. Exact; costs O(N x W), compiled (so
        that a building's tens of thousands of walls against the points a free pose is drawn
        from stay cheap).
        """
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        best = np.empty(len(p))
        _nearest_wall(p, np.ascontiguousarray(self.walls, dtype=np.float64), best)
        best[~self.inside_bounds(p) | self.inside_boxes(p)] = 0.0
        return best

    def can_hold(self, points: np.ndarray, radius: float) -> np.ndarray:
        """points (N, 2) -> bool (N,): a disc of ``radius`` metres centred there touches nothing.

        The same rule as ``blocked`` (touching a wall, within 1e-9 m, counts as blocked).
        """
        return self.clearance(points) > float(radius) + _EPS

    def blocked(self, xs: np.ndarray, ys: np.ndarray, radius: float) -> np.ndarray:
        """Which lattice points a disc of ``radius`` cannot occupy.

        xs shape (nx,), ys shape (ny,): sorted coordinates [m]. Returns bool (nx, ny), True where
        the point (xs[i], ys[j]) is outside the bounds, inside a box, or within ``radius`` of a
        wall (touching counts as blocked). Each wall is only tested against the points near it.
        """
        xs = np.asarray(xs, dtype=np.float64)
        ys = np.asarray(ys, dtype=np.float64)
        xmin, ymin, xmax, ymax = self.bounds
        out = ~(((xs > xmin) & (xs < xmax))[:, None] & ((ys > ymin) & (ys < ymax))[None, :])
        # a box covers a block of the lattice: its index ranges, found by bisection (inclusive
        # edges, as inside_boxes), so the cost is the boxes' and the points', not their product
        b = self.boxes
        i0, i1 = np.searchsorted(xs, b[:, 0], "left"), np.searchsorted(xs, b[:, 2], "right")
        j0, j1 = np.searchsorted(ys, b[:, 1], "left"), np.searchsorted(ys, b[:, 3], "right")
        for a0, a1, c0, c1 in zip(i0.tolist(), i1.tolist(), j0.tolist(), j1.tolist()):
            out[a0:a1, c0:c1] = True
        _block_near_walls(xs, ys, np.ascontiguousarray(self.walls, dtype=np.float64), float(radius) + _EPS, out)
        return out

    def random_free_pose(self, rng: np.random.Generator, clearance_m: float, *,
                         away_from: Pose | None = None, min_distance_m: float = 0.0,
                         attempts: int = 10_000) -> Pose:
        """A uniformly drawn pose whose position has at least ``clearance_m`` to every wall and
        keep-out line, where the robot is ``allowed``.

        With ``away_from``, the position is also at least ``min_distance_m`` from it.
        """
        xmin, ymin, xmax, ymax = self.bounds
        for _ in range(attempts // 100):
            pts = np.stack([rng.uniform(xmin, xmax, 100), rng.uniform(ymin, ymax, 100)], axis=1)
            ok = self.can_hold(pts, clearance_m)
            if len(self.keep_out) or len(self.keep_out_areas):
                ok &= self.allowed(pts) & (self.keep_out_clearance(pts) > clearance_m)
            if away_from is not None:
                ok &= np.hypot(pts[:, 0] - away_from.x, pts[:, 1] - away_from.y) >= min_distance_m
            if ok.any():
                x, y = pts[np.flatnonzero(ok)[0]]
                return Pose(x, y, rng.uniform(-math.pi, math.pi))
        raise MapError(f"{self.name}: found no free pose with {clearance_m} m clearance"
                       + (f" at least {min_distance_m} m from {away_from}" if away_from else ""))

    # -- rasters ---------------------------------------------------------------------------

    def _raster_shape(self, resolution: float) -> tuple[int, int]:
        if not (np.isfinite(resolution) and resolution > 0):
            raise MapError(f"{self.name}: resolution {resolution!r} must be a positive number of metres")
        nx = max(1, math.ceil(self.width / resolution - 1e-6))
        ny = max(1, math.ceil(self.height / resolution - 1e-6))
        return nx, ny

    def occupancy(self, resolution: float) -> OccupancyGrid:
        """Rasterise the obstacles at ``resolution`` metres per cell.

        A cell is occupied when a box's interior overlaps the cell's interior, or a segment
        passes through the cell (a point on a cell border belongs to the cell above/right of
        it). The bounds are the raster's edge and are not drawn into it.
        """
        nx, ny = self._raster_shape(resolution)
        xmin, ymin = self.bounds[0], self.bounds[1]
        occ = np.zeros((nx, ny), dtype=bool)
        for x0, y0, x1, y1 in self.boxes:
            i0 = max(0, math.floor((x0 - xmin) / resolution + 1e-6))
            i1 = min(nx, math.ceil((x1 - xmin) / resolution - 1e-6))
            j0 = max(0, math.floor((y0 - ymin) / resolution + 1e-6))
            j1 = min(ny, math.ceil((y1 - ymin) / resolution - 1e-6))
            occ[i0:i1, j0:j1] = True
        for seg in self.segments:
            ix, iy = _supercover((seg - [xmin, ymin, xmin, ymin]) / resolution)
            keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
            occ[ix[keep], iy[keep]] = True
        return OccupancyGrid(occ, (xmin, ymin), float(resolution))

    def configuration_space(self, resolution: float, radius: float) -> OccupancyGrid:
        """The raster of cells whose centre a robot of ``radius`` metres cannot occupy."""
        nx, ny = self._raster_shape(resolution)
        xs = self.bounds[0] + (np.arange(nx) + 0.5) * resolution
        ys = self.bounds[1] + (np.arange(ny) + 0.5) * resolution
        return OccupancyGrid(self.blocked(xs, ys, radius), (self.bounds[0], self.bounds[1]),
                             float(resolution))


def _inside_polygon(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """points (N, 2) -> bool (N,): inside the simple polygon ``corners`` (M, 2), by the
    even-odd crossing rule."""
    inside = np.zeros(len(points), dtype=bool)
    x, y = points[:, 0], points[:, 1]
    for (ax, ay), (bx, by) in zip(corners, np.roll(corners, -1, axis=0)):
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at_x = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < at_x)
    return inside


@numba.njit(cache=True)
def _nearest_wall(points, walls, out):
    """out[i] = the distance from points[i] to the nearest of walls (W, 4), inf if none: the
    point's projection onto each wall clipped to its ends."""
    for i in range(points.shape[0]):
        px, py = points[i, 0], points[i, 1]
        best = np.inf
        for w in range(walls.shape[0]):
            ax, ay = walls[w, 0], walls[w, 1]
            abx, aby = walls[w, 2] - ax, walls[w, 3] - ay
            apx, apy = px - ax, py - ay
            t = min(max((apx * abx + apy * aby) / max(abx * abx + aby * aby, 1e-18), 0.0), 1.0)
            dx, dy = apx - t * abx, apy - t * aby
            best = min(best, math.sqrt(dx * dx + dy * dy))
        out[i] = best


@numba.njit(cache=True)
def _block_near_walls(xs, ys, walls, r, out):
    """out[i, j] |= the point (xs[i], ys[j]) is within r of a wall; each wall (W, 4) is tested
    only against the points of its bounding box grown by r. The arithmetic is
    _nearest_wall's, in the same order, so the answer is the same to the last bit."""
    for w in range(walls.shape[0]):
        x0, y0, x1, y1 = walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
        i0 = np.searchsorted(xs, min(x0, x1) - r, side="left")
        i1 = np.searchsorted(xs, max(x0, x1) + r, side="right")
        j0 = np.searchsorted(ys, min(y0, y1) - r, side="left")
        j1 = np.searchsorted(ys, max(y0, y1) + r, side="right")
        abx, aby = x1 - x0, y1 - y0
        denom = max(abx * abx + aby * aby, 1e-18)
        for i in range(i0, i1):
            for j in range(j0, j1):
                apx, apy = xs[i] - x0, ys[j] - y0
                t = min(max((apx * abx + apy * aby) / denom, 0.0), 1.0)
                dx, dy = apx - t * abx, apy - t * aby
                if math.sqrt(dx * dx + dy * dy) <= r:
                    out[i, j] = True


def _supercover(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every unit cell that a segment, given in cell units, passes through: (ix, iy) int arrays.

    Cells are half-open, [c, c+1) x [r, r+1), so a point on a border belongs to the cell
    above/right of it.
    """
    x0, y0, x1, y1 = (float(v) for v in seg)
    if x0 > x1:
        x0, y0, x1, y1 = x1, y1, x0, y0
    cols = np.arange(math.floor(x0 + 1e-9), math.floor(x1 + 1e-9) + 1)
    if x1 - x0 < 1e-12:
        r0 = np.array([math.floor(min(y0, y1) + 1e-9)])
        r1 = np.array([math.floor(max(y0, y1) + 1e-9)])
    else:
        slope = (y1 - y0) / (x1 - x0)
        xa = np.maximum(cols, x0)
        xb = np.minimum(cols + 1.0, x1)
        ya, yb = y0 + slope * (xa - x0), y0 + slope * (xb - x0)
        r0 = np.floor(np.minimum(ya, yb) + 1e-9).astype(np.int64)
        r1 = np.floor(np.maximum(ya, yb) + 1e-9).astype(np.int64)
        # Where the column's right border is open and the segment climbs, the row it reaches
        # exactly at that border belongs to the next column.
        open_end = xb >= cols + 1.0
        on_row_border = np.abs(yb - np.round(yb)) < 1e-9
        r1 = np.where(open_end & on_row_border & (slope > 0), np.maximum(r1 - 1, r0), r1)
    counts = r1 - r0 + 1
    ix = np.repeat(cols, counts).astype(np.int64)
    iy = (np.repeat(r0 - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())).astype(np.int64)
    return ix, iy
