"""A synthetic building floor, written as an ARIA .map, for benchmarks and tests at building scale.

Deterministic for a seed: an outer wall, a long corridor down the middle and cross corridors,
rooms off them with a door each, furniture (desks, shelves, tables as rectangle outlines) and
clutter (short segments), every line then cut into short collinear pieces the way a map
converted from a laser scan is (ARIA's Mapper3 writes such maps: tens of thousands of small
LINES), so that the wall count is about ``walls`` however long the lines are. Pieces of one
line share their end points exactly (integer millimetres), so no ray slips between them.

``python -m beliefbot.tools.floorplan OUT.map [--width 24 --height 52 --walls 66000]`` writes
one; the benchmarks take ``--map building`` for the default floor.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from beliefbot.localization.range_cache import cache_dir

#: the floor the benchmarks call "building": 24 x 52 m, about 66,000 walls
BUILDING_SIZE_M = (24.0, 52.0)
BUILDING_WALLS = 66_000
#: part of the cached building's folder name: raise it when write_building_map draws another floor
FLOORPLAN_VERSION = 1
CORRIDOR_M = 2.0
DOOR_M = 0.9
ROOM_DEPTH_M = 4.0   # along a corridor


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def _wall_with_door(x0, y0, x1, y1, at: float) -> list[tuple[float, float, float, float]]:
    """A straight wall from (x0, y0) to (x1, y1) with a DOOR_M gap whose centre is at share ``at``."""
    length = math.hypot(x1 - x0, y1 - y0)
    a = max(0.0, at * length - DOOR_M / 2) / length
    b = min(length, at * length + DOOR_M / 2) / length
    return [(x0, y0, x0 + a * (x1 - x0), y0 + a * (y1 - y0)),
            (x0 + b * (x1 - x0), y0 + b * (y1 - y0), x1, y1)]


def floor_lines(width_m: float, height_m: float, rng: np.random.Generator) -> np.ndarray:
    """The floor's lines before cutting: ndarray (L, 4) [x0, y0, x1, y1] metres.

    A corridor along y in the middle, cross corridors every ~17 m, rooms of ROOM_DEPTH_M along
    the corridors on both sides with a door on the corridor, furniture and clutter inside.
    """
    lines: list[tuple[float, float, float, float]] = _rect(0.0, 0.0, width_m, height_m)
    cx0, cx1 = width_m / 2 - CORRIDOR_M / 2, width_m / 2 + CORRIDOR_M / 2
    n_cross = max(1, int(height_m // 17.0))
    cross = [(height_m * (i + 1) / (n_cross + 1) - CORRIDOR_M / 2,
              height_m * (i + 1) / (n_cross + 1) + CORRIDOR_M / 2) for i in range(n_cross)]
    # blocks of rooms between the outer wall, the corridors and each other
    edges = [0.0] + [v for c in cross for v in c] + [height_m]
    blocks = [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]
    for side, (xa, xb) in enumerate(((0.0, cx0), (cx1, width_m))):
        door_x = xb if side == 0 else xa  # the corridor wall of this side
        for y0, y1 in blocks:
            n_rooms = max(1, round((y1 - y0) / ROOM_DEPTH_M))
            ys = np.linspace(y0, y1, n_rooms + 1)
            for ra, rb in zip(ys[:-1], ys[1:]):
                lines += _wall_with_door(door_x, ra, door_x, rb, rng.uniform(0.3, 0.7))
                if rb < y1:
                    lines.append((xa, rb, xb, rb))
                _furnish(lines, xa, ra, xb, rb, door_x, rng)
            # the walls along the cross corridors (the outer wall closes the ends)
            for y in (y0, y1):
                if 0.0 < y < height_m:
                    lines.append((xa, y, xb, y))
    return np.array(lines, dtype=np.float64)


def _furnish(lines: list, x0: float, y0: float, x1: float, y1: float, door_x: float,
             rng: np.random.Generator) -> None:
    """Desks and shelves (rectangle outlines) and clutter (short segments) in a room, keeping
    a clear 1.2 m strip inside the door wall so the robot can come in."""
    keep = 1.2
    lo_x, hi_x = (x0 + 0.15, door_x - keep) if door_x > x0 + 1 else (door_x + keep, x1 - 0.15)
    if hi_x - lo_x < 0.6:
        return
    for _ in range(int(rng.integers(2, 5))):
        w, h = rng.uniform(0.4, 1.4), rng.uniform(0.4, 0.8)
        fx = rng.uniform(lo_x, max(lo_x, hi_x - w))
        fy = rng.uniform(y0 + 0.15, max(y0 + 0.15, y1 - 0.15 - h))
        lines += _rect(fx, fy, min(fx + w, hi_x), min(fy + h, y1 - 0.15))
    for _ in range(int(rng.integers(3, 8))):
        px, py = rng.uniform(lo_x, hi_x), rng.uniform(y0 + 0.2, y1 - 0.2)
        a, length = rng.uniform(0, math.pi), rng.uniform(0.1, 0.4)
        qx = float(np.clip(px + length * math.cos(a), lo_x, hi_x))
        qy = float(np.clip(py + length * math.sin(a), y0 + 0.15, y1 - 0.15))
        lines.append((px, py, qx, qy))


def cut_lines(lines: np.ndarray, walls: int) -> np.ndarray:
    """Cut each line into equal collinear pieces so that there are about ``walls`` in all;
    end points are rounded to whole millimetres (as an ARIA map stores them) and shared by
    neighbouring pieces. Returns int64 (W, 4) millimetres, zero-length pieces dropped."""
    lengths = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    piece = lengths.sum() / max(walls, len(lines))
    out = []
    for (x0, y0, x1, y1), length in zip(lines, lengths):
        n = max(1, int(round(length / piece)))
        s = np.linspace(0.0, 1.0, n + 1)
        pts = np.rint(np.stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0)], axis=1) * 1000).astype(np.int64)
        out.append(np.concatenate([pts[:-1], pts[1:]], axis=1))
    segs = np.concatenate(out)
    return segs[np.any(segs[:, 0:2] != segs[:, 2:4], axis=1)]


def write_building_map(path: str | Path, *, width_m: float = BUILDING_SIZE_M[0],
                       height_m: float = BUILDING_SIZE_M[1], walls: int = BUILDING_WALLS,
                       seed: int = 0) -> Path:
    """Write the floor as an ARIA .map (LINES only, millimetres) with RobotHome in the corridor."""
    rng = np.random.default_rng(seed)
    segs = cut_lines(floor_lines(width_m, height_m, rng), walls)
    path = Path(path)
    w, h = int(round(width_m * 1000)), int(round(height_m * 1000))
    with open(path, "w", encoding="ascii") as f:
        f.write(f"2D-Map\nMinPos: 0 0\nMaxPos: {w} {h}\nNumPoints: 0\nResolution: 100\n")
        f.write(f"LineMinPos: 0 0\nLineMaxPos: {w} {h}\nNumLines: {len(segs)}\n")
        f.write(f"Cairn: RobotHome {w // 2} {h // 4} 90 \"\" ICON \"Home\"\n")
        f.write("LINES\n")
        np.savetxt(f, segs, fmt="%d")
        f.write("DATA\n")
    return path


def building_map_path() -> Path:
    """The default building, written once into the cache folder (``range_cache.cache_dir``) and
    read from there by every later process; in a temporary folder if the cache folder cannot
    be written. Its name is ``building`` either way, so its tables' caches are shared."""
    folder = cache_dir() / f"building-{BUILDING_SIZE_M[0]:g}x{BUILDING_SIZE_M[1]:g}-{BUILDING_WALLS}-v{FLOORPLAN_VERSION}"
    path = folder / "building.map"
    if path.exists():
        return path
    try:
        folder.mkdir(parents=True, exist_ok=True)
        partial = folder / f"building.map.{os.getpid()}.partial"
        write_building_map(partial)
        os.replace(partial, path)
        return path
    except OSError:
        return write_building_map(Path(tempfile.mkdtemp(prefix="beliefbot-building-")) / "building.map")


def resolve_map(spec: str) -> str:
    """A benchmark's ``--map``: ``building`` is the synthetic floor, anything else a map as
    ``load_map`` takes it (a built-in world's name or a file)."""
    return str(building_map_path()) if spec == "building" else spec


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m beliefbot.tools.floorplan",
                                     description="write a synthetic building floor as an ARIA .map")
    parser.add_argument("out", metavar="OUT.map")
    parser.add_argument("--width", type=float, default=BUILDING_SIZE_M[0], help="metres (default 24)")
    parser.add_argument("--height", type=float, default=BUILDING_SIZE_M[1], help="metres (default 52)")
    parser.add_argument("--walls", type=int, default=BUILDING_WALLS, help="about this many LINES (default 66000)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not (args.width >= 8 and args.height >= 8 and args.walls >= 1):
        print("floorplan: expected --width and --height of at least 8 m and --walls >= 1", file=sys.stderr)
        return 2
    path = write_building_map(args.out, width_m=args.width, height_m=args.height, walls=args.walls,
                              seed=args.seed)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
