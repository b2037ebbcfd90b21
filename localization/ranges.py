"""The expected-range table: every sonar's nominal reading from every cell of a pose grid.

For cell (ix, iy) and heading bin itheta, sonar i sits at the cell's pose composed with its
mounting (``geometry.sonars[i]``) and reads the distance along its centre ray to the nearest
wall of ``map.walls``, clipped to [min_range, max_range] (max_range when nothing is in range).

The structure that makes this fast: for one (theta, sonar) every cell casts in the same
direction from the same offset, so a wall's ray parameter t and segment parameter u are affine
in the cell's coordinates; the direct kernel evaluates them for a whole column of cells with a
few multiply-adds per wall. Maps with many walls (rasters, ARIA DATA points, floors of tens of
thousands of short LINES) instead sweep each such column over only the walls its rays can
reach: the walls of the vertical strip the rays cross (``WallStrips``). A wall then hits the rays
of an interval of cells, found in a few branch-free operations that numba vectorises, and only
those few (cell, wall) pairs are tested by the exact ray-segment formula. Both kernels are
checked against ``expected_ranges_reference``, plain numpy. ``walk_ray`` (one ray through a grid
of wall buckets) serves callers that cast single rays, such as the particle filter.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
from tqdm import tqdm

from beliefbot.maps import PIONEER_3DX, Map, RobotGeometry, compose_poses
from beliefbot.maps.files import OutputError
from beliefbot.maps.rays import PARALLEL, U_SLACK, cast_rays

from .errors import LocalizationError
from .grid import PoseGrid
from .range_cache import (CacheWriter, bins_cache_path, load_cached_bins, load_cached_ranges, read_cached_pieces,
                          store_cached_ranges)
from .sensor import quantize_ranges, range_step

log = logging.getLogger(__name__)

#: Above this many walls the strip sweep beats testing every wall (see `beliefbot bench ranges`).
STRIP_WALLS = 256

# The kernels' copy of maps.rays' tolerances (numba reads module globals as constants).
_U_SLACK = U_SLACK
_PARALLEL = PARALLEL
#: Target mean number of walls per bucket, and the most buckets a grid may have.
_WALLS_PER_BUCKET = 2.0
_MAX_BUCKETS = 1 << 22
_FAR = 1e300
#: Strips are max_range / this wide: a column's rays then read at most two strips' width of
#: walls beyond the ones they can reach.
_STRIPS_PER_RANGE = 64

METHODS = ("auto", "direct", "strips")


# -- public API ----------------------------------------------------------------------------


def expected_ranges(map: Map, grid: PoseGrid, geometry: RobotGeometry = PIONEER_3DX, *,
                    cache: bool = True, progress: bool | None = None) -> np.ndarray:
    """The nominal reading of every sonar from every cell: ndarray (nx, ny, ntheta, n_sonars).

    float32 metres in [geometry.min_range, geometry.max_range], read-only. With ``cache``, a
    table built before for the same map, grid, geometry and range limits is loaded from
    ``ranges_cache_path`` instead of computed, and a new one is stored there (a file that is
    unreadable or does not fit is rebuilt; one that cannot be written is logged and skipped).
    ``progress``: a bar while building; None shows it only on a terminal.
    """
    _check_inputs(map, grid, geometry)
    if not cache:
        return build_expected_ranges(map, grid, geometry, progress=progress)
    table = load_cached_ranges(map, grid, geometry)
    if table is None:
        table = build_expected_ranges(map, grid, geometry, progress=progress)
        try:
            store_cached_ranges(map, grid, geometry, table)
        except OutputError as exc:
            log.warning("expected ranges: %s", exc)
    return table


def build_expected_ranges(map: Map, grid: PoseGrid, geometry: RobotGeometry = PIONEER_3DX, *,
                          method: str = "auto", progress: bool | None = None) -> np.ndarray:
    """Compute the table without the cache; same result as ``expected_ranges``.

    method: "direct" tests every wall for every ray, "strips" only the walls of the strip each
    column of rays crosses, "auto" picks strips above STRIP_WALLS walls.
    """
    _check_inputs(map, grid, geometry)
    if method not in METHODS:
        raise LocalizationError(f"expected-range method '{method}': expected one of "
                                f"{', '.join(METHODS)}")
    sweep = _Sweep.prepare(map, grid, geometry, _auto_method(map) if method == "auto" else method)
    out = np.empty((*grid.shape, geometry.n_sonars), dtype=np.float32)
    start = time.perf_counter()
    with _bar(map, grid, progress) as bar:
        # Each call is one parallel region that waits for its slowest thread; on a shared
        # machine a region per chunk costs more than the work, so split only for a bar.
        for it0, it1 in _chunks(grid.ntheta, grid.ntheta if bar.disable else -(-grid.ntheta // 24)):
            sweep.fill(it0, it1, out[:, :, it0:it1])
            bar.update(it1 - it0)
    log.debug("expected ranges: %s %s by %s in %.3f s", map.name, grid.shape, sweep.method,
              time.perf_counter() - start)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class RangeBins:
    """The table as the filter keeps it: bins ndarray (ntheta, nx, ny, n_sonars) uint8,
    heading-major, each ``sensor.quantize_ranges(range, max_range)`` of the table's entry
    [ix, iy, itheta, sonar]; max_range [m] the geometry's."""

    bins: np.ndarray
    max_range: float


#: the bins are built a few heading bins at a time, through a float32 piece of about this many
#: entries (and the float32 cache is read a few x rows at a time)
_PIECE_ENTRIES = 1 << 22


def expected_range_bins(map: Map, grid: PoseGrid, geometry: RobotGeometry = PIONEER_3DX, *,
                        cache: bool = True, progress: bool | None = None) -> RangeBins:
    """The table quantised for the filter, never holding the float32 table whole.

    The same bins as quantising ``expected_ranges``. With ``cache``, they are read from their
    own cache file (``bins_cache_path``: uint8, a quarter of the float32 table's), else made
    from the float32 table's cache file if there is one (a few x rows at a time), else built
    (a few heading bins at a time) and stored in their cache file.
    """
    _check_inputs(map, grid, geometry)
    n_sonars = geometry.n_sonars
    rmax = float(geometry.max_range)
    shape = (grid.ntheta, grid.nx, grid.ny, n_sonars)
    bins_path = bins_cache_path(map, grid, geometry)
    if cache:
        bins = load_cached_bins(bins_path, shape)
        if bins is not None:
            return RangeBins(bins, rmax)
    bins = np.empty(shape, dtype=np.uint8)
    rows = max(1, _PIECE_ENTRIES // (grid.ny * grid.ntheta * n_sonars))

    def place(ix0: int, piece: np.ndarray) -> None:
        bins[:, ix0:ix0 + len(piece)] = quantize_ranges(piece, rmax).transpose(2, 0, 1, 3)

    if not (cache and read_cached_pieces(map, grid, geometry, rows, place)):
        sweep = _Sweep.prepare(map, grid, geometry, _auto_method(map))
        thetas = min(grid.ntheta, max(1, _PIECE_ENTRIES // (grid.nx * grid.ny * n_sonars)))
        piece = np.empty((grid.nx, grid.ny, thetas, n_sonars), dtype=np.float32)
        with _bar(map, grid, progress) as bar:
            for it0, it1 in _chunks(grid.ntheta, piece.shape[2]):
                out = piece[:, :, :it1 - it0]
                sweep.fill(it0, it1, out)
                _quantise_into(out, range_step(rmax), rmax, bins[it0:it1])
                bar.update(it1 - it0)
    if cache:
        writer = CacheWriter(bins_path, shape, np.uint8)
        try:
            writer.write(bins)
            writer.commit()
        finally:
            writer.discard()
    return RangeBins(bins, rmax)


@dataclass(frozen=True, eq=False)
class _Sweep:
    """The table's kernels set up for one map, grid and ring (the wall strips built once):
    ``fill`` computes any run of heading bins."""

    method: str
    xs: np.ndarray
    ys: np.ndarray
    offsets: np.ndarray
    directions: np.ndarray
    walls: np.ndarray
    rmin: float
    rmax: float
    strips: WallStrips | None = None
    mirrored: WallStrips | None = None
    along_y: np.ndarray | None = None

    @classmethod
    def prepare(cls, map: Map, grid: PoseGrid, geometry: RobotGeometry, method: str) -> _Sweep:
        offsets, directions = sonar_offsets(grid, geometry)
        walls = np.ascontiguousarray(map.walls, dtype=np.float64)
        common = dict(method=method, xs=np.ascontiguousarray(grid.xs), ys=np.ascontiguousarray(grid.ys),
                      offsets=offsets, directions=directions, walls=walls, rmin=float(geometry.min_range),
                      rmax=float(geometry.max_range))
        if method == "direct":
            return cls(**common)
        # a column's rays read the walls of a strip rmax |dx| wide: rays closer to the x axis than
        # to y are swept on the grid mirrored about x = y (t and u do not change), through out.T
        return cls(**common, strips=WallStrips.build(walls, map.bounds, common["rmax"]),
                   mirrored=WallStrips.build(np.ascontiguousarray(walls[:, [1, 0, 3, 2]]),
                                             tuple(map.bounds[i] for i in (1, 0, 3, 2)), common["rmax"]),
                   along_y=np.abs(directions[..., 1]) >= np.abs(directions[..., 0]))

    def fill(self, it0: int, it1: int, out: np.ndarray) -> None:
        """out[:, :, j, k] = the table's entries of heading bin it0 + j, sonar k; out (nx, ny,
        it1 - it0, n_sonars) float32, any strides."""
        offsets, directions = self.offsets[it0:it1], self.directions[it0:it1]
        n = it1 - it0
        if self.method == "direct":
            _direct_kernel(self.xs, self.ys, offsets, directions, self.walls, 0, n, self.rmin, self.rmax, out)
            return
        along_y = np.ascontiguousarray(self.along_y[it0:it1])
        _strip_kernel(self.xs, self.ys, offsets, directions, *self.strips.kernel_args(), along_y, 0, n,
                      self.rmin, self.rmax, out)
        _strip_kernel(self.ys, self.xs, np.ascontiguousarray(offsets[..., ::-1]),
                      np.ascontiguousarray(directions[..., ::-1]), *self.mirrored.kernel_args(), ~along_y, 0, n,
                      self.rmin, self.rmax, out.transpose(1, 0, 2, 3))


@numba.njit(parallel=True, cache=True)
def _quantise_into(piece, step, rmax, bins):
    """bins[j, ix, iy, k] = sensor.quantize_ranges(piece[ix, iy, j, k], rmax), the same
    arithmetic (clip in float64, divide by the step, round half to even) in one parallel pass."""
    nx, ny, nt, ns = piece.shape
    for ix in numba.prange(nx):
        for iy in range(ny):
            for j in range(nt):
                for k in range(ns):
                    r = min(max(np.float64(piece[ix, iy, j, k]), 0.0), rmax)
                    bins[j, ix, iy, k] = np.uint8(np.rint(r / step))


def _chunks(n: int, size: int) -> list[tuple[int, int]]:
    """[(start, stop)] of runs of at most ``size`` covering range(n)."""
    return [(i, min(n, i + size)) for i in range(0, n, max(1, size))]


def _bar(map: Map, grid: PoseGrid, progress: bool | None) -> tqdm:
    return tqdm(total=grid.ntheta, desc=f"expected ranges {map.name} {grid.nx}x{grid.ny}x{grid.ntheta}",
                unit="theta", leave=False, disable=None if progress is None else not progress)


def _auto_method(map: Map) -> str:
    return "strips" if len(map.walls) > STRIP_WALLS else "direct"


def expected_ranges_reference(map: Map, grid: PoseGrid,
                              geometry: RobotGeometry = PIONEER_3DX) -> np.ndarray:
    """The same table by the textbook ray-segment formula in plain numpy (slow; for tests)."""
    _check_inputs(map, grid, geometry)
    offsets, directions = sonar_offsets(grid, geometry)
    walls = np.asarray(map.walls, dtype=np.float64)
    cx, cy = np.meshgrid(grid.xs, grid.ys, indexing="ij")
    out = np.empty((*grid.shape, geometry.n_sonars), dtype=np.float32)
    for it in range(grid.ntheta):
        for k in range(geometry.n_sonars):
            p = np.stack([cx.ravel() + offsets[it, k, 0], cy.ravel() + offsets[it, k, 1]], axis=1)
            nearest, _ = cast_rays(p, directions[it, k][None, :], walls)
            ranges = np.clip(nearest, geometry.min_range, geometry.max_range)
            out[:, :, it, k] = ranges.reshape(grid.nx, grid.ny)
    return out


def ranges_at_poses(map: Map, poses: np.ndarray, geometry: RobotGeometry = PIONEER_3DX) -> np.ndarray:
    """Nominal readings from arbitrary poses (not grid cells), for calibration and checks.

    poses: (N, 3) [x m, y m, theta rad] in the map frame. Returns ndarray (N, n_sonars),
    float64 metres, clipped to [min_range, max_range] exactly as the table is.
    """
    sonars = compose_poses(poses, geometry.sonar_array()).reshape(-1, 3)
    origins = sonars[:, 0:2]
    directions = np.stack([np.cos(sonars[:, 2]), np.sin(sonars[:, 2])], axis=1)
    walls = np.asarray(map.walls, dtype=np.float64)
    out, _ = cast_rays(origins, directions, walls)
    return np.clip(out, geometry.min_range, geometry.max_range).reshape(-1, geometry.n_sonars)


def sonar_offsets(grid: PoseGrid,
                  geometry: RobotGeometry = PIONEER_3DX) -> tuple[np.ndarray, np.ndarray]:
    """Where each sonar sits and points for each heading bin, the same for every cell.

    Returns offsets (ntheta, n_sonars, 2) [m], the sonar's origin minus the cell centre in the
    world frame, and directions (ntheta, n_sonars, 2), unit vectors; both float64. The origin of
    sonar k from cell (ix, iy, it) is (xs[ix], ys[iy]) + offsets[it, k].
    """
    headings = np.zeros((grid.ntheta, 3))
    headings[:, 2] = grid.thetas
    sonars = compose_poses(headings, geometry.sonar_array())  # (ntheta, n_sonars, 3)
    offsets = sonars[..., 0:2]
    directions = np.stack([np.cos(sonars[..., 2]), np.sin(sonars[..., 2])], axis=-1)
    return np.ascontiguousarray(offsets), np.ascontiguousarray(directions)


# -- checks and the cache files ------------------------------------------------------------


def _check_inputs(map: Map, grid: PoseGrid, geometry: RobotGeometry) -> None:
    if grid.map is not map and grid.map.content_hash != map.content_hash:
        raise LocalizationError(f"grid {grid!r} was made for map '{grid.map.name}', "
                                f"not for '{map.name}'")
    lo, hi = geometry.min_range, geometry.max_range
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise LocalizationError(f"geometry {geometry.name}: range limits [{lo}, {hi}] m; expected "
                                "0 <= min_range < max_range, finite")
    if geometry.n_sonars == 0:
        raise LocalizationError(f"geometry {geometry.name}: has no sonars")


# -- wall buckets --------------------------------------------------------------------------


@dataclass(frozen=True)
class WallBuckets:
    """A uniform grid of square buckets over the walls; each bucket lists the walls touching it.

    origin (x, y) [m] is the lower-left corner, cell the bucket side [m], shape (gnx, gny).
    Bucket (bx, by) has index bx * gny + by; its walls are ids[starts[b]:starts[b + 1]] (int64),
    indices into the wall array. A wall on a bucket border is listed in both buckets.
    """

    origin: tuple[float, float]
    cell: float
    shape: tuple[int, int]
    starts: np.ndarray
    ids: np.ndarray

    @classmethod
    def build(cls, walls: np.ndarray, bounds: tuple[float, float, float, float],
              max_range: float) -> WallBuckets:
        """Buckets over the map's bounds and every wall, sized for a few walls per bucket."""
        ends = walls.reshape(-1, 2)
        lo = np.minimum(bounds[:2], ends.min(axis=0, initial=np.inf))
        hi = np.maximum(bounds[2:], ends.max(axis=0, initial=-np.inf))
        width, height = float(hi[0] - lo[0]), float(hi[1] - lo[1])
        cell = math.sqrt(width * height * _WALLS_PER_BUCKET / max(1, len(walls)))
        cell = max(cell, math.sqrt(width * height / _MAX_BUCKETS), max_range / 512.0)
        gnx = max(1, math.ceil(width / cell))
        gny = max(1, math.ceil(height / cell))
        starts, ids = _fill_buckets(walls, float(lo[0]), float(lo[1]), cell, gnx, gny)
        return cls((float(lo[0]), float(lo[1])), cell, (gnx, gny), starts, ids)


@numba.njit(cache=True)
def _segment_touches_box(ax, ay, ex, ey, x0, y0, x1, y1):
    """Liang-Barsky: does the segment a + u e, u in [0, 1], meet the box [x0, x1] x [y0, y1]?"""
    u0, u1 = 0.0, 1.0
    for p, q in ((-ex, ax - x0), (ex, x1 - ax), (-ey, ay - y0), (ey, y1 - ay)):
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                u0 = max(u0, r)
            else:
                u1 = min(u1, r)
    return u0 <= u1


@numba.njit(cache=True)
def _fill_buckets(walls, gx0, gy0, cell, gnx, gny):
    """CSR lists of the walls touching each (slightly padded) bucket: starts, ids."""
    starts = np.zeros(gnx * gny + 1, dtype=np.int64)
    ids = np.empty(0, dtype=np.int64)
    for fill in (False, True):  # count, then fill
        if fill:
            starts[1:] = np.cumsum(starts[1:])
            ids = np.empty(starts[-1], dtype=np.int64)
        pad = 1e-9 * cell
        cursor = starts[:-1].copy()
        for w in range(walls.shape[0]):
            ax, ay, bx, by = walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
            i0 = min(max(math.floor((min(ax, bx) - gx0 - pad) / cell), 0), gnx - 1)
            i1 = min(max(math.floor((max(ax, bx) - gx0 + pad) / cell), 0), gnx - 1)
            j0 = min(max(math.floor((min(ay, by) - gy0 - pad) / cell), 0), gny - 1)
            j1 = min(max(math.floor((max(ay, by) - gy0 + pad) / cell), 0), gny - 1)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    x0, y0 = gx0 + i * cell - pad, gy0 + j * cell - pad
                    x1, y1 = x0 + cell + 2.0 * pad, y0 + cell + 2.0 * pad
                    if not _segment_touches_box(ax, ay, bx - ax, by - ay, x0, y0, x1, y1):
                        continue
                    b = i * gny + j
                    if fill:
                        ids[cursor[b]] = w
                        cursor[b] += 1
                    else:
                        starts[b + 1] += 1
    return starts, ids


# -- kernels -------------------------------------------------------------------------------


@numba.njit(parallel=True, fastmath=True, cache=True)
def _direct_kernel(xs, ys, offsets, directions, walls, it0, it1, rmin, rmax, out):
    """Fill out[:, :, it0:it1, :] testing every wall: one job per (theta, x column).

    In a column the origin is (px, ys[iy] + oy), so t and u are affine in ys[iy]: t = t0 + y t1,
    u = u0 + y u1 with per-wall constants, and the loop over iy vectorises.
    """
    nx, ny = xs.size, ys.size
    ns, nw = offsets.shape[1], walls.shape[0]
    for job in numba.prange((it1 - it0) * nx):
        it = it0 + job // nx
        ix = job % nx
        best = np.empty((ns, ny))
        for k in range(ns):
            px = xs[ix] + offsets[it, k, 0]
            oy = offsets[it, k, 1]
            dx, dy = directions[it, k, 0], directions[it, k, 1]
            row = best[k]
            for iy in range(ny):
                row[iy] = rmax
            for w in range(nw):
                ax, ay = walls[w, 0], walls[w, 1]
                ex, ey = walls[w, 2] - ax, walls[w, 3] - ay
                denom = dx * ey - dy * ex
                if abs(denom) <= _PARALLEL * (abs(ex) + abs(ey)):
                    continue
                inv = 1.0 / denom
                # with p = (px, y): cross(a - p, e) = (ax - px) ey - (ay - y) ex, likewise for d
                t0 = ((ax - px) * ey - (ay - oy) * ex) * inv
                t1 = ex * inv
                u0 = ((ax - px) * dy - (ay - oy) * dx) * inv
                u1 = dx * inv
                for iy in range(ny):
                    y = ys[iy]
                    t = t0 + y * t1
                    u = u0 + y * u1
                    old = row[iy]
                    hit = (t >= 0.0) & (u >= -_U_SLACK) & (u <= 1.0 + _U_SLACK) & (t < old)
                    row[iy] = t if hit else old
        for iy in range(ny):
            for k in range(ns):
                out[ix, iy, it, k] = max(best[k, iy], rmin)


@numba.njit(fastmath={"contract", "nsz", "arcp"}, cache=True)
def walk_ray(px, py, dx, dy, walls, gx0, gy0, cell, gnx, gny, starts, ids, rmax):
    """Distance along p + t d to the nearest wall, or rmax, visiting buckets in ray order (DDA)."""
    gx1, gy1 = gx0 + gnx * cell, gy0 + gny * cell
    tlo, thi = 0.0, rmax
    for p, d, lo, hi in ((px, dx, gx0, gx1), (py, dy, gy0, gy1)):
        if d == 0.0:
            if p < lo or p > hi:
                return rmax
        else:
            ta, tb = (lo - p) / d, (hi - p) / d
            tlo = max(tlo, min(ta, tb))
            thi = min(thi, max(ta, tb))
    if tlo > thi:
        return rmax
    bx = min(max(math.floor((px + tlo * dx - gx0) / cell), 0), gnx - 1)
    by = min(max(math.floor((py + tlo * dy - gy0) / cell), 0), gny - 1)
    stepx = 1 if dx > 0.0 else -1
    stepy = 1 if dy > 0.0 else -1
    best = rmax
    while True:
        for n in range(starts[bx * gny + by], starts[bx * gny + by + 1]):
            w = ids[n]
            ax, ay = walls[w, 0], walls[w, 1]
            ex, ey = walls[w, 2] - ax, walls[w, 3] - ay
            denom = dx * ey - dy * ex
            if abs(denom) <= _PARALLEL * (abs(ex) + abs(ey)):
                continue
            qx, qy = ax - px, ay - py
            t = (qx * ey - qy * ex) / denom
            u = (qx * dy - qy * dx) / denom
            if t >= 0.0 and u >= -_U_SLACK and u <= 1.0 + _U_SLACK and t < best:
                best = t
        # where the ray leaves this bucket through its x and its y borders
        tx = (gx0 + (bx + (stepx > 0)) * cell - px) / dx if dx != 0.0 else _FAR
        ty = (gy0 + (by + (stepy > 0)) * cell - py) / dy if dy != 0.0 else _FAR
        t_exit = min(tx, ty)
        if best <= t_exit or t_exit >= thi:
            return best
        if tx < ty:
            bx += stepx
            if bx < 0 or bx >= gnx:
                return best
        else:
            by += stepy
            if by < 0 or by >= gny:
                return best


# -- wall strips and the strip sweep -------------------------------------------------------


#: A ray (or wall) with |dx| (|ex|) below this is steep: t or u barely depends on a cell's y.
_STEEP = 1e-9


@dataclass(frozen=True)
class WallStrips:
    """The walls sorted into vertical strips of equal width, for the strip sweep.

    Strip s covers x in [x0 + s width, x0 + (s + 1) width); a wall belongs to every strip its
    x-range (widened by the segment slack) meets. ``walls`` (7, W) float64, rows ax, ay, ex, ey
    (the wall from (ax, ay) to (ax + ex, ay + ey)), 1 / ex (0 when steep), steep (1.0 when
    |ex| < _STEEP) and the |cross(d, e)| at or below which a ray is parallel to it (as the
    reference decides), lists each wall once, under the first strip it meets: strip s's are walls[:, starts[s]:
    starts[s + 1]]. ``extra`` (7, E) lists them again under each further strip they reach, in
    extra[:, extra_starts[s]:extra_starts[s + 1]]. Rays whose hits can only lie in strips s0..s1
    then need the walls of strips s0..s1 and the extras of s0: every wall they can hit, once.
    ``widest``: the most walls one such column reads, for its scratch space.
    """

    x0: float
    width: float
    n: int
    walls: np.ndarray
    starts: np.ndarray
    extra: np.ndarray
    extra_starts: np.ndarray
    widest: int

    @classmethod
    def build(cls, walls: np.ndarray, bounds: tuple[float, float, float, float],
              max_range: float) -> WallStrips:
        """Strips of max_range / _STRIPS_PER_RANGE over the map's bounds and every wall."""
        xs = walls[:, 0::2]
        x0 = min(bounds[0], float(xs.min(initial=np.inf)))
        x1 = max(bounds[2], float(xs.max(initial=-np.inf)))
        width = max_range / _STRIPS_PER_RANGE
        n = max(1, math.ceil((x1 - x0) / width))
        ex, ey = walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]
        pad = _U_SLACK * np.abs(ex) + 1e-9
        first = np.clip(np.floor((xs.min(axis=1) - pad - x0) / width), 0, n - 1).astype(np.int64)
        last = np.clip(np.floor((xs.max(axis=1) + pad - x0) / width), 0, n - 1).astype(np.int64)
        steep = np.abs(ex) < _STEEP
        rows = np.stack([walls[:, 0], walls[:, 1], ex, ey,
                         np.divide(1.0, ex, out=np.zeros_like(ex), where=~steep), steep.astype(np.float64),
                         _PARALLEL * (np.abs(ex) + np.abs(ey))])
        order = np.argsort(first, kind="stable")
        starts = np.searchsorted(first[order], np.arange(n + 1)).astype(np.int64)
        # the extras: wall i again under strips first[i] + 1 .. last[i]
        again = last - first
        owner = np.repeat(np.arange(len(walls)), again)
        strip = np.repeat(first + 1, again) + np.arange(len(owner)) - np.repeat(np.cumsum(again) - again, again)
        order2 = np.argsort(strip, kind="stable")
        extra_starts = np.searchsorted(strip[order2], np.arange(n + 1)).astype(np.int64)
        # a column reads at most `reach` consecutive strips of walls (see _strip_kernel)
        reach = min(n, math.ceil(max_range / width) + 2)
        widest = max(int(np.max(starts[reach:] - starts[:-reach])), int(np.max(np.diff(extra_starts))), 1)
        return cls(x0, width, n, np.ascontiguousarray(rows[:, order]), starts,
                   np.ascontiguousarray(rows[:, owner[order2]]), extra_starts, widest)

    def kernel_args(self) -> tuple:
        return (self.x0, self.width, self.n, self.walls, self.starts, self.extra, self.extra_starts,
                self.widest)


@numba.njit(fastmath=True, cache=True)
def _candidate_rows(walls, n0, n1, px, y0, inv_hy, ny, dx, dy, inv_dx, steep_ray, rmax, err, x_margin,
                    lo_out, hi_out):
    """For walls[:, n0:n1] and the rays d from (px, y0 + j / inv_hy), j = 0 .. ny - 1: the j
    interval [lo_out, hi_out] (floats, empty when lo > hi) whose rays may hit each wall.

    Branch-free so that numba vectorises it. With p = (px, y), u = (cu + y dx) / denom and
    t = (ct + y ex) / denom, so u in [-slack, 1 + slack] and t in [0, rmax] are intervals of y;
    each is widened by more than its rounding error, at most err / |divisor| (the exact test
    decides), and is all y when its divisor is (nearly) 0. A steep ray stays within
    x_margin [m] of x = px wherever it can hit, so it can hit only walls whose x-range comes
    that close to px. inv_dx and inv_ex are never infinite, so fastmath is safe.
    """
    big = 1e300
    for n in range(n0, n1):
        ax, ay, ex, ey = walls[0, n], walls[1, n], walls[2, n], walls[3, n]
        inv_ex, steep, parallel = walls[4, n], walls[5, n], walls[6, n]
        denom = dx * ey - dy * ex
        qx = ax - px
        cu = qx * dy - ay * dx
        ct = qx * ey - ay * ex
        a = (-_U_SLACK * denom - cu) * inv_dx
        b = ((1.0 + _U_SLACK) * denom - cu) * inv_dx
        m = err * abs(inv_dx) + 1e-9
        ulo = -big if steep_ray else min(a, b) - m
        uhi = big if steep_ray else max(a, b) + m
        a = -ct * inv_ex
        b = (rmax * denom - ct) * inv_ex
        m = err * abs(inv_ex) + 1e-9
        tlo = -big if steep > 0.5 else min(a, b) - m
        thi = big if steep > 0.5 else max(a, b) + m
        lo = np.ceil(max((max(ulo, tlo) - y0) * inv_hy - 1e-6, -1.0))
        hi = np.floor(min((min(uhi, thi) - y0) * inv_hy + 1e-6, float(ny)))
        near = (px >= min(ax, ax + ex) - x_margin) & (px <= max(ax, ax + ex) + x_margin)
        lo_out[n - n0] = lo
        hi_out[n - n0] = hi if (abs(denom) > parallel) & (near | (not steep_ray)) else lo - 1.0


@numba.njit(cache=True)
def _hit_rows(walls, n0, n1, px, oy, ys, dx, dy, lo, hi, pick, best):
    """The exact ray-segment test (the reference's) for each wall and its candidate rays."""
    ny = best.size
    count = 0
    for m in range(n1 - n0):  # the walls with candidates, without a branch per wall
        pick[count] = m
        count += lo[m] <= hi[m]
    for c in range(count):
        m = pick[c]
        n = n0 + m
        ax, ay, ex, ey = walls[0, n], walls[1, n], walls[2, n], walls[3, n]
        denom = dx * ey - dy * ex
        qx = ax - px
        for j in range(max(int(lo[m]), 0), min(int(hi[m]), ny - 1) + 1):
            qy = ay - (ys[j] + oy)
            t = (qx * ey - qy * ex) / denom
            u = (qx * dy - qy * dx) / denom
            old = best[j]  # a select, not a branch: which rows hit is unpredictable
            hit = (t >= 0.0) & (u >= -_U_SLACK) & (u <= 1.0 + _U_SLACK) & (t < old)
            best[j] = t if hit else old


@numba.njit(fastmath=True, cache=True)
def _shadow_rows(walls, n0, n1, dx, dy, slope, y0, inv_hy, margin, lo_out, hi_out):
    """For walls[:, n0:n1] and rays along d (not steep): the interval of rows, at a column x = 0,
    whose rays pass within the segment slack of each wall; a column at px shifts it by
    px slope inv_hy rows (``_shifted_rows``); slope = dy / dx. Empty (lo > hi) for a wall the
    ray is parallel to.

    The ray from (px, y) meets the wall's line at u = (cu + y dx) / denom, so u in [-slack,
    1 + slack] is y between where the rays through the slack-widened end points start:
    end_y - (end_x - px) dy / dx. ``margin`` [m] bounds the rounding of the exact test's u
    mapped to y (err / |dx|, as in ``_candidate_rows``); this formula's own is far smaller.
    """
    big = 1e300
    for n in range(n0, n1):
        ax, ay, ex, ey, parallel = walls[0, n], walls[1, n], walls[2, n], walls[3, n], walls[6, n]
        ya = (ay - _U_SLACK * ey) - (ax - _U_SLACK * ex) * slope
        yb = (ay + (1.0 + _U_SLACK) * ey) - (ax + (1.0 + _U_SLACK) * ex) * slope
        lo = (min(ya, yb) - margin - y0) * inv_hy
        hi = (max(ya, yb) + margin - y0) * inv_hy
        crosses = abs(dx * ey - dy * ex) > parallel
        lo_out[n - n0] = lo if crosses else big
        hi_out[n - n0] = hi if crosses else -big


@numba.njit(fastmath=True, cache=True)
def _shifted_rows(lo0, hi0, m0, m1, shift, ny, lo_out, hi_out):
    """lo_out, hi_out[m - m0] = the row interval [lo0, hi0][m] shifted by ``shift`` rows,
    rounded inwards to whole rows within [-1, ny] (floats, empty when lo > hi)."""
    for m in range(m0, m1):
        lo_out[m - m0] = np.ceil(max(lo0[m] + shift - 1e-6, -1.0))
        hi_out[m - m0] = np.floor(min(hi0[m] + shift + 1e-6, float(ny)))


#: Columns of rays that share one pass of ``_shadow_rows`` over their walls.
_BLOCK_COLUMNS = 16


@numba.njit(parallel=True, cache=True)
def _strip_kernel(xs, ys, offsets, directions, x0, width, n_strips, walls, starts, extra, extra_starts,
                  widest, use, it0, it1, rmin, rmax, out):
    """Fill out[:, :, it, k] for it in [it0, it1) and the sonars k with use[it, k], one column of
    rays at a time: one job per (theta, block of _BLOCK_COLUMNS x columns), all its sonars, so
    that out[ix, iy, it, :] is written at once.

    The rays of sonar k from column ix start at (px, ys[iy] + oy) and hit walls at x in
    [px, px + rmax dx], so they need only the strips there. A wall's rows depend on px only
    by a shift, so a job finds them once per sonar for the walls of its block's strips and
    shifts them per column. Steep rays (all x = px) and each column's extra walls take
    ``_candidate_rows``, which also bounds t. ys must be evenly spaced.
    """
    nx, ny = xs.size, ys.size
    ns = offsets.shape[1]
    n_blocks = (nx + _BLOCK_COLUMNS - 1) // _BLOCK_COLUMNS
    inv_hy = (ny - 1) / (ys[ny - 1] - ys[0]) if ny > 1 else 1.0
    # 1e-12 times a bound on the terms of the interval ends (cu, ct, denom (1 + slack), denom
    # rmax, with coordinates, offsets and wall extents at most `size`): far above their
    # rounding error, a few 1e-16 of it
    size = max(np.abs(walls[0:4]).max() if walls.shape[1] else 0.0, np.abs(xs).max(), np.abs(ys).max(),
               np.abs(offsets).max())
    err = 1e-12 * (8.0 + 4.0 * rmax) * (size + 1.0)
    # where a steep ray (|dx| < _STEEP) can hit, as far from x = px as the computed u lets the
    # point hit be from the segment (within err, the slack 1e-9 |e|), plus |dx / dy| times
    # the hit's distance in y from the origin (at most 2 size)
    x_margin = err + 8e-9 * (size + 1.0)
    for job in numba.prange((it1 - it0) * n_blocks):
        it = it0 + job // n_blocks
        c0 = job % n_blocks * _BLOCK_COLUMNS
        c1 = min(nx, c0 + _BLOCK_COLUMNS)
        # per sonar: each column's strips, and the rows of the walls of the block's strips
        first = np.zeros((ns, c1 - c0), dtype=np.int64)
        last = np.zeros((ns, c1 - c0), dtype=np.int64)
        shadows = np.zeros(ns + 1, dtype=np.int64)  # sonar k's rows: lo0, hi0[shadows[k]:shadows[k + 1]]
        for k in range(ns):
            reach = rmax * directions[it, k, 0]
            for c in range(c0, c1):
                px = xs[c] + offsets[it, k, 0]
                first[k, c - c0] = min(max(math.floor((px + min(reach, 0.0) - 1e-9 - x0) / width), 0), n_strips - 1)
                last[k, c - c0] = min(max(math.floor((px + max(reach, 0.0) + 1e-9 - x0) / width), 0), n_strips - 1)
            shaded = use[it, k] and abs(directions[it, k, 0]) >= _STEEP
            shadows[k + 1] = shadows[k] + (starts[last[k].max() + 1] - starts[first[k].min()] if shaded else 0)
        lo0 = np.empty(shadows[ns])
        hi0 = np.empty(shadows[ns])
        for k in range(ns):
            if shadows[k + 1] > shadows[k]:
                dx, dy = directions[it, k, 0], directions[it, k, 1]
                b0 = starts[first[k].min()]
                _shadow_rows(walls, b0, b0 + shadows[k + 1] - shadows[k], dx, dy, dy / dx, ys[0] + offsets[it, k, 1],
                             inv_hy, err / abs(dx) + 1e-9, lo0[shadows[k]:], hi0[shadows[k]:])
        best = np.empty((ns, ny))
        lo = np.empty(widest)
        hi = np.empty(widest)
        pick = np.empty(widest, dtype=np.int64)
        for c in range(c0, c1):
            for k in range(ns):
                if not use[it, k]:
                    continue
                px = xs[c] + offsets[it, k, 0]
                oy = offsets[it, k, 1]
                dx, dy = directions[it, k, 0], directions[it, k, 1]
                steep_ray = abs(dx) < _STEEP
                inv_dx = 0.0 if steep_ray else 1.0 / dx
                y0 = ys[0] + oy
                s0, s1 = first[k, c - c0], last[k, c - c0]
                row = best[k]
                row[:] = rmax
                n0, n1 = starts[s0], starts[s1 + 1]
                if steep_ray:
                    _candidate_rows(walls, n0, n1, px, y0, inv_hy, ny, dx, dy, inv_dx, steep_ray, rmax, err, x_margin,
                                    lo, hi)
                else:
                    m0 = shadows[k] + n0 - starts[first[k].min()]
                    _shifted_rows(lo0, hi0, m0, m0 + n1 - n0, px * (dy / dx) * inv_hy, ny, lo, hi)
                _hit_rows(walls, n0, n1, px, oy, ys, dx, dy, lo, hi, pick, row)
                n0, n1 = extra_starts[s0], extra_starts[s0 + 1]
                _candidate_rows(extra, n0, n1, px, y0, inv_hy, ny, dx, dy, inv_dx, steep_ray, rmax, err, x_margin,
                                lo, hi)
                _hit_rows(extra, n0, n1, px, oy, ys, dx, dy, lo, hi, pick, row)
            for iy in range(ny):
                for k in range(ns):
                    if use[it, k]:
                        out[c, iy, it, k] = max(best[k, iy], rmin)
