"""Benchmark: the expected-range table against casting the same rays with PyBullet.

The tutorial world on a 100 x 100 x 72 grid (5.76 million rays): the numba table (median of
--repeat builds, cache off), PyBullet's rayTestBatch over the simulator's scene of the same
map (sim.world.build_world, one run), and how often the two agree within 2 cm on rays from
free cells. Also: numba's cold compile time (in a subprocess with an empty numba cache) and
its first call here (loaded from numba's cache), the plain numpy reference, the strip sweep
on a large synthetic ARIA map, and the memory-bandwidth probe (an in-place multiply of a
float64 array of the grid's size).

With ``--map PATH`` (``--map building``: the synthetic 24 x 52 m floor of 66,000 walls) and
``--grid G`` (default about 10 cm and 5 degrees): that table (median of at least 3 builds)
against the probe, the filter's range bins built the filter's way (bins_s_median: a few
heading bins at a time, quantised, no cache), and PyBullet over SAMPLED_RAYS of its rays chosen
at random, its time scaled to all of them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from beliefbot.sim.bullet import p

from beliefbot.localization import PoseGrid
from beliefbot.localization.grid import default_shape
from beliefbot.localization.ranges import (build_expected_ranges, expected_range_bins, expected_ranges_reference,
                                           sonar_offsets)
from beliefbot.maps import PIONEER_3DX, Map, load_aria_map, load_map
from beliefbot.sim.sonar import SonarModel
from beliefbot.sim.world import build_world

from .bench_maps import write_large_aria_map
from .floorplan import resolve_map

SHAPE = (100, 100, 72)
SONAR_HEIGHT_M = SonarModel.ideal().height_m  # the simulator's sonars, inside its walls
# rayTestBatch refuses more than 16384 rays and silently drops one at exactly 16384
_RAY_BATCH = 16_000

_COMPILE_SNIPPET = """
import json, time
t0 = time.perf_counter()
from beliefbot.localization import PoseGrid
from beliefbot.localization.ranges import build_expected_ranges
from beliefbot.maps import load_map
world = load_map("tutorial")
t1 = time.perf_counter()
build_expected_ranges(world, PoseGrid(world, 2), method="direct", progress=False)
t2 = time.perf_counter()
build_expected_ranges(world, PoseGrid(world, 2), method="strips", progress=False)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "direct_s": t2 - t1, "strips_s": t3 - t2}))
"""


def _cold_compile_s() -> dict:
    """Compile times of the kernels in a fresh process whose numba cache is empty."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        done = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET], env=env, check=True,
                              capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _ray_ends(grid: PoseGrid, geometry, index: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Origins and ends (M, 3) of the table's rays, all of them (index None) or those at the
    flat indices ``index`` into (nx, ny, ntheta, n_sonars), at the simulator's sonar height."""
    offsets, directions = sonar_offsets(grid, geometry)
    shape = (*grid.shape, geometry.n_sonars)
    flat = np.arange(int(np.prod(shape))) if index is None else index
    ix, iy, it, k = np.unravel_index(flat, shape)
    origins = np.empty((len(flat), 3))
    origins[:, 0] = grid.xs[ix] + offsets[it, k, 0]
    origins[:, 1] = grid.ys[iy] + offsets[it, k, 1]
    origins[:, 2] = SONAR_HEIGHT_M
    ends = origins.copy()
    ends[:, :2] += geometry.max_range * directions[it, k]
    return origins, ends


def _pybullet_ranges(world: Map, grid: PoseGrid, index: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Ranges by rayTestBatch on all threads over the simulator's scene of ``world``, for the
    rays ``_ray_ends`` names (shaped like the table when index is None); seconds casting."""
    client = p.connect(p.DIRECT)
    try:
        build_world(world, client)
        origins, ends = _ray_ends(grid, PIONEER_3DX, index)
        fraction = np.empty(len(origins))
        seconds = 0.0
        for start in range(0, len(origins), _RAY_BATCH):
            sl = slice(start, start + _RAY_BATCH)
            frm, to = origins[sl].tolist(), ends[sl].tolist()
            t0 = time.perf_counter()
            hits = p.rayTestBatch(frm, to, numThreads=0, physicsClientId=client)
            fraction[sl] = [h[2] if h[0] >= 0 else 1.0 for h in hits]
            seconds += time.perf_counter() - t0
            if len(hits) != len(frm):
                raise RuntimeError(f"rayTestBatch returned {len(hits)} results for {len(frm)} rays")
    finally:
        p.disconnect(client)
    ranges = np.clip(fraction * PIONEER_3DX.max_range, PIONEER_3DX.min_range, PIONEER_3DX.max_range)
    if index is None:
        ranges = ranges.reshape(*grid.shape, PIONEER_3DX.n_sonars)
    return ranges.astype(np.float32), seconds


def _probe_s(cells: int, repeat: int = 5) -> float:
    """The memory-bandwidth probe: an in-place multiply of a float64 array of ``cells``."""
    a = np.ones(cells)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        a *= 1.0000001
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _median_build_s(world: Map, grid: PoseGrid, repeat: int) -> tuple[np.ndarray, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        table = build_expected_ranges(world, grid, PIONEER_3DX, progress=False)
        times.append(time.perf_counter() - t0)
    return table, float(np.median(times))


#: rays cast by PyBullet on a --map, sampled from the table's and scaled up
SAMPLED_RAYS = 200_000


def _on_map(args, repeat: int) -> dict:
    """The table of ``--map`` on ``--grid`` (default about 10 cm and 5 degrees) against PyBullet
    over a sample of its rays, scaled to all of them; the probe of the grid's size."""
    world = load_map(resolve_map(args.map))
    shape = tuple(args.grid) if args.grid else default_shape(world)
    grid = PoseGrid(world, *shape)
    build_expected_ranges(world, PoseGrid(world, 2), PIONEER_3DX, progress=False)  # loaded or compiled
    table, fast_s = _median_build_s(world, grid, repeat)
    bins_s = []
    for _ in range(repeat):  # the filter's way: bins a few heading bins at a time, no cache
        t0 = time.perf_counter()
        expected_range_bins(world, grid, PIONEER_3DX, cache=False, progress=False)
        bins_s.append(time.perf_counter() - t0)
    probe_s = _probe_s(grid.size)
    rng = np.random.default_rng(0)
    index = np.sort(rng.choice(table.size, size=min(SAMPLED_RAYS, table.size), replace=False))
    bullet, bullet_s = _pybullet_ranges(world, grid, index)
    bullet_all_s = bullet_s * table.size / len(index)
    ix, iy = np.unravel_index(index, table.shape)[:2]
    free = grid.free[ix, iy]
    error = np.abs(table.reshape(-1)[index] - bullet)[free]
    return {
        "map": world.name, "walls": len(world.walls), "grid": "x".join(map(str, shape)), "rays": int(table.size),
        "fast_s_median": fast_s, "fast_mrays_per_s": table.size / fast_s / 1e6,
        "bins_s_median": float(np.median(bins_s)), "bins_over_fast": float(np.median(bins_s)) / fast_s,
        "probe_ms": probe_s * 1e3, "fast_over_probe": fast_s / probe_s,
        "pybullet_sampled_rays": len(index), "pybullet_s_sampled": bullet_s, "pybullet_s_scaled": bullet_all_s,
        "speedup_vs_pybullet": bullet_all_s / fast_s,
        "free_rays_sampled": int(error.size), "agree_2cm_fraction_free": float(np.mean(error <= 0.02)),
        "error_p99_m_free": float(np.percentile(error, 99)),
    }


def run(args) -> dict:
    repeat = args.repeat or 5
    if getattr(args, "map", None):
        return _on_map(args, max(3, repeat // 2))
    compile_s = _cold_compile_s()
    world = load_map("tutorial")
    grid = PoseGrid(world, *SHAPE)
    t0 = time.perf_counter()
    build_expected_ranges(world, PoseGrid(world, 2), PIONEER_3DX, progress=False)
    first_call_s = time.perf_counter() - t0
    table, fast_s = _median_build_s(world, grid, repeat)

    t0 = time.perf_counter()
    reference = expected_ranges_reference(world, grid, PIONEER_3DX)
    numpy_s = time.perf_counter() - t0
    bullet, bullet_s = _pybullet_ranges(world, grid)
    free = np.broadcast_to(grid.free[:, :, None, None], table.shape)
    error = np.abs(table - bullet)[free]

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "large.map"
        write_large_aria_map(path)
        large = load_aria_map(path)
    _, large_s = _median_build_s(large, PoseGrid(large, *SHAPE), max(1, repeat // 2))

    return {
        "grid": "x".join(map(str, SHAPE)), "rays": int(table.size), "walls": len(world.walls),
        "numba_compile_s": compile_s["direct_s"] + compile_s["strips_s"],
        "numba_compile_direct_s": compile_s["direct_s"],
        "numba_first_call_cached_s": first_call_s,
        "fast_s_median": fast_s,
        "fast_mrays_per_s": table.size / fast_s / 1e6,
        "probe_ms": _probe_s(grid.size) * 1e3,
        "pybullet_s": bullet_s,
        "pybullet_mrays_per_s": table.size / bullet_s / 1e6,
        "speedup_vs_pybullet": bullet_s / fast_s,
        "numpy_reference_s": numpy_s,
        "speedup_vs_numpy": numpy_s / fast_s,
        "reference_max_abs_diff_m": float(np.abs(table - reference).max()),
        "free_rays": int(error.size),
        "agree_2cm_fraction_free": float(np.mean(error <= 0.02)),
        "error_p99_m_free": float(np.percentile(error, 99)),
        "error_max_m_free": float(error.max()),
        "large_map_walls": len(large.walls),
        "large_map_strips_s_median": large_s,
    }
