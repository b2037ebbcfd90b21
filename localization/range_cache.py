"""The expected-range tables' cache: files under ``cache_dir()``, keyed by what decides a table.

A float32 table (``expected_ranges``) and the filter's uint8 bins (``expected_range_bins``) are
stored as .npy files named by the map and the grid, keyed by a hash of the algorithm version,
the map's content, the grid's cells and the ring. A file that is unreadable or holds the wrong
shape, dtype or values is logged and rebuilt; one that cannot be written is logged and skipped.
Files are written whole or not at all (``maps.files.AtomicFile``).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np

from beliefbot.maps import PIONEER_3DX, Map, RobotGeometry
from beliefbot.maps.files import AtomicFile, OutputError, write_bytes_atomic

from .grid import PoseGrid

log = logging.getLogger("beliefbot.localization.ranges")

#: Bump when the table's numbers could change for the same inputs; old cache files then miss.
ALGORITHM_VERSION = 2


#: a cache file is written only if the disk keeps this much free beside it
DISK_SPARE = 1 << 30


def cache_dir() -> Path:
    """Where caches live: $BELIEFBOT_CACHE, else ~/.cache/beliefbot."""
    env = os.environ.get("BELIEFBOT_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "beliefbot"


def ranges_cache_path(map: Map, grid: PoseGrid, geometry: RobotGeometry = PIONEER_3DX) -> Path:
    """The cache file for this table: named by the map and the grid, keyed by a hash.

    The key covers the algorithm version, the map's content, the grid's cell centres and
    heading bins, the sonar mountings and the range limits (not the robot's radius, which
    only decides the free mask).
    """
    h = hashlib.sha256()
    h.update(json.dumps({
        "algorithm": ALGORITHM_VERSION, "map": map.content_hash, "shape": list(grid.shape),
        "sonars": np.round(geometry.sonar_array(), 9).tolist(),
        "min_range": float(geometry.min_range), "max_range": float(geometry.max_range),
    }, sort_keys=True).encode())
    for axis in (grid.xs, grid.ys, grid.thetas):
        h.update(np.round(axis, 9).tobytes())
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", map.name)[:40] or "map"
    shape = "x".join(str(n) for n in grid.shape)
    return cache_dir() / "expected-ranges" / f"{name}-{shape}-{h.hexdigest()[:20]}.npy"


def bins_cache_path(map: Map, grid: PoseGrid, geometry: RobotGeometry = PIONEER_3DX) -> Path:
    """The cache file of the filter's range bins: beside the float32 table's, the same key."""
    path = ranges_cache_path(map, grid, geometry)
    return path.with_name(f"{path.stem}-bins.npy")


def load_cached_bins(path: Path, shape: tuple[int, ...]) -> np.ndarray | None:
    """The cached bins, or None when missing, unreadable or not what was expected (logged)."""
    bins = _load_cache_file(path)
    if bins is None:
        return None
    if bins.dtype != np.uint8 or bins.shape != shape:
        log.warning("expected ranges: rebuilding cache %s: it holds %s %s, expected uint8 %s",
                    path, bins.dtype, bins.shape, shape)
        return None
    return bins


def _load_cache_file(path: Path) -> np.ndarray | None:
    """A cache file's array, or None when there is none or it cannot be read (logged)."""
    if not path.is_file():
        return None
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        log.warning("expected ranges: rebuilding unreadable cache %s (%s)", path, exc)
        return None


def load_cached_ranges(map: Map, grid: PoseGrid,
                       geometry: RobotGeometry = PIONEER_3DX) -> np.ndarray | None:
    """The cached table (read-only), or None when missing, unreadable or not what was expected."""
    path = ranges_cache_path(map, grid, geometry)
    table = _load_cache_file(path)
    if table is None:
        return None
    shape = (*grid.shape, geometry.n_sonars)
    lo, hi = np.float32(geometry.min_range), np.float32(geometry.max_range)  # as stored
    problem = None
    if table.dtype != np.float32 or table.shape != shape:
        problem = f"holds {table.dtype} {table.shape}, expected float32 {shape}"
    elif not (np.all(table >= lo) and np.all(table <= hi)):
        problem = f"holds values outside [{geometry.min_range}, {geometry.max_range}] m or NaN"
    if problem:
        log.warning("expected ranges: rebuilding cache %s: it %s", path, problem)
        return None
    table.setflags(write=False)
    return table


def store_cached_ranges(map: Map, grid: PoseGrid, geometry: RobotGeometry,
                        table: np.ndarray) -> Path:
    """Write ``table`` as .npy to its cache file, all or nothing; returns the path."""
    path = ranges_cache_path(map, grid, geometry)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write the cache {path.parent} ({exc.strerror}); set "
                          "BELIEFBOT_CACHE to a writable folder") from None
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(table, dtype=np.float32), allow_pickle=False)
    write_bytes_atomic(path, buffer.getvalue())
    return path


def read_cached_pieces(map: Map, grid: PoseGrid, geometry: RobotGeometry, rows: int, place) -> bool:
    """Feed the cached table to ``place(ix0, piece)`` a few rows at a time; False (having fed
    nothing usable) when the cache is missing or not what was expected."""
    path = ranges_cache_path(map, grid, geometry)
    if not path.is_file():
        return False
    shape = (*grid.shape, geometry.n_sonars)
    lo, hi = np.float32(geometry.min_range), np.float32(geometry.max_range)
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            header = read_header(f)
            if header != (shape, False, np.dtype(np.float32)):
                log.warning("expected ranges: rebuilding cache %s: it holds %s, expected float32 %s",
                            path, header, shape)
                return False
            per_row = shape[1] * shape[2] * shape[3]
            for ix0 in range(0, shape[0], rows):
                n = min(rows, shape[0] - ix0)
                piece = np.fromfile(f, dtype=np.float32, count=n * per_row)
                if piece.size != n * per_row:
                    raise ValueError("the file is shorter than its header says")
                if not (np.all(piece >= lo) and np.all(piece <= hi)):
                    log.warning("expected ranges: rebuilding cache %s: it holds values outside [%s, %s] m "
                                "or NaN", path, geometry.min_range, geometry.max_range)
                    return False
                place(ix0, piece.reshape(n, *shape[1:]))
    except (OSError, ValueError, EOFError) as exc:
        log.warning("expected ranges: rebuilding unreadable cache %s (%s)", path, exc)
        return False
    return True



class CacheWriter:
    """A .npy cache file written piece by piece beside its place, renamed over it when whole
    (through ``maps.files.AtomicFile``, so it gets a plain file's permissions).

    A cache that cannot be written (no folder, no room for it, a failing write) is logged and
    skipped: the table is still returned, only not kept."""

    def __init__(self, path: Path, shape: tuple[int, ...], dtype=np.float32):
        self._path = path
        self._dtype = np.dtype(dtype)
        self._file: AtomicFile | None = None
        size = math.prod(shape) * self._dtype.itemsize
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            free = shutil.disk_usage(path.parent).free
            if free < size + DISK_SPARE:
                log.warning("expected ranges: not caching %s: it takes %.0f MB and %s has %.0f MB free",
                            path.name, size / 1e6, path.parent, free / 1e6)
                return
            self._file = AtomicFile(path)
        except (OSError, OutputError) as exc:
            log.warning("expected ranges: cannot write the cache %s (%s); set BELIEFBOT_CACHE to a "
                        "writable folder", path.parent, getattr(exc, "strerror", None) or exc)
            return
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": self._dtype.str, "fortran_order": False,
                                                      "shape": shape})
        self._write(header.getvalue())

    def _write(self, data) -> None:
        if self._file is None:
            return
        try:
            self._file.write(data)
        except OutputError as exc:
            log.warning("expected ranges: %s", exc)
            self._file = None

    def write(self, piece: np.ndarray) -> None:
        self._write(np.ascontiguousarray(piece, dtype=self._dtype).data)

    def commit(self) -> None:
        if self._file is None:
            return
        try:
            self._file.commit()
        except OutputError as exc:
            log.warning("expected ranges: %s", exc)
        self._file = None

    def discard(self) -> None:
        if self._file is not None:
            self._file.discard()
            self._file = None
