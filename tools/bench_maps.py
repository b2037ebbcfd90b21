"""Benchmark: loading a large ARIA map (tens of metres, tens of thousands of DATA points)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from beliefbot.maps import load_aria_map


def write_large_aria_map(path: Path, *, size_mm: int = 40_000, n_points: int = 50_000, seed: int = 0) -> None:
    """A synthetic ARIA map: a square room of ``size_mm`` with wall points and scattered clutter."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, size_mm, n_points // 2)
    side = rng.integers(0, 4, n_points // 2)
    wall = np.stack([np.select([side == 0, side == 1, side == 2], [t, size_mm, t], 0),
                     np.select([side == 0, side == 1, side == 2], [0, t, size_mm], t)], axis=1)
    clutter = rng.uniform(0.1 * size_mm, 0.9 * size_mm, (n_points - len(wall), 2))
    points = np.concatenate([wall, clutter]).astype(np.int64)
    lines = [f"{size_mm // 4} {size_mm // 2} {size_mm // 2} {size_mm // 2}"]
    with open(path, "w") as f:
        f.write("2D-Map\nMinPos: 0 0\nMaxPos: %d %d\nNumPoints: %d\nResolution: 100\n" % (size_mm, size_mm, len(points)))
        f.write("LineMinPos: 0 0\nLineMaxPos: %d %d\nNumLines: 1\n" % (size_mm, size_mm))
        f.write(f"Cairn: RobotHome {size_mm // 3} {size_mm // 3} 0 \"\" ICON \"Home\"\n")
        f.write("LINES\n" + "\n".join(lines) + "\nDATA\n")
        np.savetxt(f, points, fmt="%d")


def run(args) -> dict:
    repeat = args.repeat or 3
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "large.map"
        write_large_aria_map(path)
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            world = load_aria_map(path)
            times.append(time.perf_counter() - t0)
    return {"aria_points": 50_000, "aria_size_m": 40.0, "aria_load_s_median": float(np.median(times)),
            "boxes": int(len(world.boxes)), "walls": int(len(world.walls))}
