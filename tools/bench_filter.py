"""Benchmark: one grid-filter update (predict + correct), numba kernels against the numpy reference.

Both implementations run the same sequence of odometry deltas and readings on the tutorial
world's expected-range table (from the cache, built on the first run), timed in the same run:
fast_ms is the default numba filter (on large grids, two chunks per update run on one thread
or two, whichever the last updates found faster), one_thread_ms and two_threads_ms the numba
filter fixed to one and to two threads, numpy_ms the plain reference; all medians of one
update (predict + correct).
"""

from __future__ import annotations

import time

import numpy as np

from beliefbot.localization import GridFilter, PoseGrid, expected_ranges
from beliefbot.maps import Pose, load_map


def _updates(grid: PoseGrid, table: np.ndarray, n: int, seed: int) -> list[tuple[Pose, np.ndarray]]:
    """n (odometry delta, reading) pairs: a robot turning on the spot, noisy sonars."""
    rng = np.random.default_rng(seed)
    ix, iy, ith = grid.nx // 10, grid.ny // 2, 0
    steps = []
    for _ in range(n):
        delta = Pose(0.05 + rng.normal(0, 0.01), rng.normal(0, 0.005), 0.1 + rng.normal(0, 0.02))
        ith = (ith + 1) % grid.ntheta
        reading = np.clip(table[ix, iy, ith] + rng.normal(0, 0.1, table.shape[-1]), 0, 5.0)
        steps.append((delta, reading))
    return steps


def _time_updates(filt: GridFilter, steps, warmup: int) -> list[float]:
    times = []
    for i, (delta, reading) in enumerate(steps):
        t0 = time.perf_counter()
        filt.predict(delta)
        filt.correct(reading)
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    return times


def _case(shape: tuple[int, int, int], repeat: int, numpy_repeat: int, seed: int) -> dict:
    world = load_map("tutorial")
    grid = PoseGrid(world, *shape)
    table = expected_ranges(world, grid)
    fast = GridFilter(grid, table)
    serial = GridFilter(grid, table, threads=1)
    parallel = GridFilter(grid, table, threads=2)
    ref = GridFilter(grid, table, backend="numpy")
    # first calls load (or compile) the kernels: keep them out of the timings
    for filt in (fast, serial, parallel, ref):
        filt.predict(Pose(0.0, 0.0, 0.0))
        filt.correct(table[0, 0, 0])
        _ = filt.belief
        filt.reset_uniform()
    warmup = 3
    fast_ms = np.median(_time_updates(fast, _updates(grid, table, repeat + warmup, seed), warmup)) * 1e3
    serial_ms = np.median(_time_updates(serial, _updates(grid, table, repeat + warmup, seed), warmup)) * 1e3
    parallel_ms = np.median(_time_updates(parallel, _updates(grid, table, repeat + warmup, seed), warmup)) * 1e3
    ref_ms = np.median(_time_updates(ref, _updates(grid, table, numpy_repeat + warmup, seed), warmup)) * 1e3
    # what reading the belief out costs (a copy in the public layout), for the record
    t0 = time.perf_counter()
    for _ in range(5):
        _ = fast.belief
    belief_ms = (time.perf_counter() - t0) / 5 * 1e3
    return {"fast_ms": float(fast_ms), "numpy_ms": float(ref_ms), "speedup": float(ref_ms / fast_ms),
            "chunks": fast.threads, "one_thread_ms": float(serial_ms), "two_threads_ms": float(parallel_ms),
            "belief_copy_ms": float(belief_ms)}


#: (name, grid shape, updates timed for the numpy reference)
CASES = (("100x100x72", (100, 100, 72), 5), ("20x20x20", (20, 20, 20), 20))


def run(args) -> dict:
    repeat = args.repeat or 40
    figures: dict = {}
    for name, shape, numpy_repeat in CASES:
        for key, value in _case(shape, repeat, numpy_repeat, seed=0).items():
            figures[f"{name}_{key}"] = value
    return figures
