"""Occupancy mapping with known poses: range scans into a log-odds grid, written as a ROS
map_server map (YAML + PGM).

Each beam marks the cells it passes through as free and the cell of its return as occupied,
once per scan (a cell a scan both passes and hits counts as hit). A cell's log-odds is the sum
of its evidence, ``hits * LOG_ODDS_HIT + misses * LOG_ODDS_MISS``, from a prior of 0 (p = 0.5),
and map_server's thresholds (occupied above 0.65, free below 0.196) make it occupied, free or
unknown. Rays are marched in steps of half a cell, each only as far as its own return, vectorised
over every beam of a batch of scans; a ray that only grazes a cell's corner may skip it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import MapError
from .files import write_bytes_atomic, write_text_atomic

#: evidence of one return in a cell: log(0.7 / 0.3), a hit is right 70% of the time
LOG_ODDS_HIT = math.log(0.7 / 0.3)
#: evidence of one beam passing through a cell: log(0.4 / 0.6)
LOG_ODDS_MISS = math.log(0.4 / 0.6)
#: map_server's default thresholds on the occupancy probability
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
#: map_saver's grey levels: occupied, free, unknown
PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205
#: ray samples marched at once (bounds the memory, about 100 bytes a sample)
_SAMPLES_PER_BATCH = 4_000_000


@dataclass(frozen=True)
class LogOddsGrid:
    """An occupancy grid: log_odds ndarray (nx, ny) float64 indexed [ix, iy]; cell (ix, iy) spans
    x in origin[0] + [ix, ix + 1) * resolution_m, likewise y (metres)."""

    log_odds: np.ndarray
    origin: tuple[float, float]
    resolution_m: float

    def probability(self) -> np.ndarray:
        """Occupancy probability per cell, ndarray (nx, ny) float64 in (0, 1)."""
        return 1.0 / (1.0 + np.exp(-self.log_odds))

    def occupied(self) -> np.ndarray:
        """Cells above map_server's occupied threshold, ndarray (nx, ny) bool."""
        return self.probability() > OCCUPIED_THRESH

    def free(self) -> np.ndarray:
        """Cells below map_server's free threshold, ndarray (nx, ny) bool."""
        return self.probability() < FREE_THRESH

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Cell indices of points (..., 2) [m]: ndarray (..., 2) int64 (may fall outside)."""
        return np.floor((np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution_m).astype(np.int64)

    def image(self) -> np.ndarray:
        """The map_saver picture: ndarray (ny, nx) uint8, top row at the largest y."""
        values = np.full(self.log_odds.shape, PGM_UNKNOWN, dtype=np.uint8)
        values[self.free()] = PGM_FREE
        values[self.occupied()] = PGM_OCCUPIED
        return np.ascontiguousarray(values.T[::-1])


def build_occupancy(origins: np.ndarray, angles: np.ndarray, ranges: np.ndarray, *, resolution_m: float,
                    max_range_m: float, margin_m: float = 1.0) -> LogOddsGrid:
    """Map from scans taken at known poses.

    origins: ndarray (n_scans, 2) metres, each scan's sensor position in the world. angles:
    ndarray (n_scans, n_beams) radians, each beam's world heading. ranges: ndarray (n_scans,
    n_beams) metres; ``inf`` (or anything at or beyond ``max_range_m``) is no return: the beam
    clears cells up to ``max_range_m`` and marks none. The grid spans every origin and every
    return with ``margin_m`` to spare; what lies beyond is left out.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    angles = np.asarray(angles, dtype=np.float64)
    ranges = np.asarray(ranges, dtype=np.float64)
    if angles.shape != ranges.shape or angles.shape[0] != origins.shape[0]:
        raise MapError(f"scans: origins {origins.shape}, angles {angles.shape} and ranges {ranges.shape} "
                       "do not agree; expected (n, 2), (n, m), (n, m)")
    if not (resolution_m > 0 and max_range_m > 0):
        raise MapError(f"resolution {resolution_m} m and max range {max_range_m} m: expected positive numbers")
    hit = np.isfinite(ranges) & (ranges < max_range_m)
    reach = np.where(hit, ranges, max_range_m)
    ends = origins[:, None, :] + reach[..., None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    points = np.concatenate([origins, ends[hit]])
    lo = np.floor((points.min(axis=0) - margin_m) / resolution_m) * resolution_m
    hi = points.max(axis=0) + margin_m
    shape = tuple(int(v) for v in np.ceil((hi - lo) / resolution_m))
    n_cells = shape[0] * shape[1]
    hits = np.zeros(n_cells, dtype=np.int64)
    misses = np.zeros(n_cells, dtype=np.int64)

    step = 0.5 * resolution_m
    n_samples = np.ceil(reach / step).astype(np.int64)                   # (n_scans, n_beams)
    per_scan = n_samples.sum(axis=1)
    first = 0
    while first < len(origins):
        # a batch of whole scans, about _SAMPLES_PER_BATCH samples
        last = first + max(1, int(np.searchsorted(np.cumsum(per_scan[first:]), _SAMPLES_PER_BATCH)))
        sl = slice(first, last)
        counts = n_samples[sl].ravel()                                         # (b * m,)
        beam = np.repeat(np.arange(counts.size), counts)                       # each sample's beam
        start = np.repeat(np.cumsum(counts) - counts, counts)
        along = (np.arange(beam.size) - start + 0.5) * step                    # [m] from the origin
        scan = beam // angles.shape[1]                                         # within the batch
        heading = angles[sl].ravel()[beam]
        sx = origins[sl, 0][scan] + np.cos(heading) * along
        sy = origins[sl, 1][scan] + np.sin(heading) * along
        cells, within = _cells(sx, sy, lo, resolution_m, shape)
        # free: samples before the return (or up to max range), inside the grid, never in a hit cell
        keep = (along < reach[sl].ravel()[beam]) & within
        free_keys = _unique_keys(scan[keep] * n_cells + cells[keep])
        hit_cells, _ = _cells(ends[sl, :, 0], ends[sl, :, 1], lo, resolution_m, shape)
        scan_of_beam = np.arange(last - first, dtype=np.int64)[:, None]
        hit_keys = _unique_keys((scan_of_beam * n_cells + hit_cells)[hit[sl]])
        at = np.minimum(np.searchsorted(hit_keys, free_keys), max(hit_keys.size - 1, 0))
        if hit_keys.size:
            free_keys = free_keys[hit_keys[at] != free_keys]
        hits += np.bincount(hit_keys % n_cells, minlength=n_cells)
        misses += np.bincount(free_keys % n_cells, minlength=n_cells)
        first = last
    log_odds = (hits * LOG_ODDS_HIT + misses * LOG_ODDS_MISS).reshape(shape)
    return LogOddsGrid(log_odds=log_odds, origin=(float(lo[0]), float(lo[1])), resolution_m=float(resolution_m))


def _unique_keys(keys: np.ndarray) -> np.ndarray:
    """The distinct values of an int64 array, sorted. Samples along a ray repeat their cell in
    runs, which are dropped first (cheap) before the sort. (np.sort, not np.unique: numpy's
    hash-based unique is many times slower on millions of int64.)"""
    if keys.size:
        keys = np.sort(keys[np.r_[True, keys[1:] != keys[:-1]]])
        keys = keys[np.r_[True, keys[1:] != keys[:-1]]]
    return keys


def _cells(x: np.ndarray, y: np.ndarray, lo: np.ndarray, resolution_m: float,
           shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell indices ix * ny + iy of points (clipped into the grid), and which points lie in it."""
    ix = np.floor((x - lo[0]) / resolution_m).astype(np.int64)
    iy = np.floor((y - lo[1]) / resolution_m).astype(np.int64)
    within = (ix >= 0) & (ix < shape[0]) & (iy >= 0) & (iy < shape[1])
    return np.clip(ix, 0, shape[0] - 1) * shape[1] + np.clip(iy, 0, shape[1] - 1), within


def write_map_server(yaml_path: str | Path, grid: LogOddsGrid, *, name: str | None = None) -> Path:
    """Write ``grid`` as a map_server map: the YAML at ``yaml_path`` and a PGM beside it with the
    same stem, each moved into place whole. ``name`` (optional) is recorded in the YAML for
    ``load_map``. Returns the PGM's path."""
    import cv2

    yaml_path = Path(yaml_path)
    pgm_path = yaml_path.with_suffix(".pgm")
    ok, data = cv2.imencode(".pgm", grid.image())
    if not ok:
        raise MapError(f"{pgm_path}: could not encode the map as PGM")
    write_bytes_atomic(pgm_path, data.tobytes())
    lines = [f"image: {pgm_path.name}", f"resolution: {grid.resolution_m!r}",
             f"origin: [{grid.origin[0]!r}, {grid.origin[1]!r}, 0.0]", "negate: 0",
             f"occupied_thresh: {OCCUPIED_THRESH}", f"free_thresh: {FREE_THRESH}", "mode: trinary"]
    if name is not None:
        lines.append(f"name: {json.dumps(name)}")
    write_text_atomic(yaml_path, "\n".join(lines) + "\n")
    return pgm_path
