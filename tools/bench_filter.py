"""Benchmark: grid-filter updates against a memory-bandwidth probe, and the memory they take.

Every configuration runs in a fresh process (so its peak resident memory, VmHWM, is its own),
with its table from the cache (built on the first run). Each process times, in the same run:

- probe_ms: one in-place numpy multiply of a float64 array with as many elements as the grid
  has cells (what one pass over a belief-sized array costs on this machine, now);
- full_ms: a full predict + correct from the uniform belief (the default filter with selective
  updates off, on its default threads, filter.default_threads: chunks), and full_ratio =
  full_ms / probe_ms;
- tracking_ms: the selective updates of a robot followed along a path once the belief has
  concentrated (median), tracking_ratio, tracking_mean_ratio (all of that run's updates, the
  full one in every SELECTIVE_FULL_EVERY included, over the probes' total), and
  selective_share, the share of the updates done selectively;
- numpy_ms: the plain reference (small grids only), peak_rss_mb;
- refit_ms: the default sonar model's refit (``adaptive``: the M-step of each of its starts
  and their components rebuilt for every sonar and band, and the table of the start in use, as
  every few confident updates), median, and refit_ratio = refit_ms / full_ms;
  refit_one_start_ms: the same model with its base start alone, alternating with it, and
  refit_starts_ratio = refit_ms / refit_one_start_ms.

Without --map: the tutorial world at 100 x 100 x 72 and 20 x 20 x 20. With ``--map PATH``
(``--map building``: the synthetic 24 x 52 m floor of tools/floorplan.py) and ``--grid G``
(default: about 10 cm and 5 degrees): that grid with the 8-sonar ring and the 16-sonar p3dx
ring (sixteen_over_eight: the ratio of their full updates, each over its own probe), and a whole ``beliefbot run`` on it
(simulator included, ``--run-steps`` steps, no video): run_peak_rss_mb.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from beliefbot.behaviors.runs import default_sensor
from beliefbot.localization import GridFilter, PoseGrid
from beliefbot.localization.grid import default_shape
from beliefbot.localization.ranges import RangeBins, expected_range_bins
from beliefbot.maps import PIONEER_3DX, Pose, load_map, robot_type

from .floorplan import resolve_map

#: the 16-sonar ring of the p3dx (front and rear), from maps' robot types
P3DX_16 = robot_type("p3dx").geometry

#: (name, world, grid shape) without --map
CASES = (("100x100x72", "tutorial", (100, 100, 72)), ("20x20x20", "tutorial", (20, 20, 20)))
#: the numpy reference is timed on grids up to this many cells
NUMPY_MAX_CELLS = 1_000_000
RUN_STEPS = 60


def _path(grid: PoseGrid, n: int, seed: int) -> list[tuple[Pose, Pose]]:
    """n (odometry delta, true pose after it) of a robot driving through free cells."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(grid.free)
    ix, iy = free[len(free) // 2]
    pose = Pose(grid.xs[ix], grid.ys[iy], 0.0)
    steps = []
    for _ in range(n):
        delta = Pose(0.1 + rng.normal(0, 0.01), rng.normal(0, 0.005), rng.normal(0, 0.1))
        nxt = pose @ delta
        cell = grid.pose_to_indices(nxt) if grid.map.inside_bounds(np.array([[nxt.x, nxt.y]]))[0] else None
        if cell is None or not grid.free[cell[0], cell[1]]:
            delta = Pose(0.0, 0.0, math.pi / 2)  # turn instead of driving into a wall
            nxt = pose @ delta
        pose = nxt
        steps.append((delta, pose))
    return steps


def _reading(grid: PoseGrid, table: RangeBins, pose: Pose, rng: np.random.Generator) -> np.ndarray:
    """The table's reading at ``pose`` with 5 cm of noise, metres."""
    ix, iy, it = grid.pose_to_indices(pose)
    step = table.max_range / 255.0
    return np.clip(table.bins[it, ix, iy].astype(np.float64) * step + rng.normal(0, 0.05, table.bins.shape[-1]),
                   0.0, table.max_range)


def _paired(cells: int, fn, repeat: int) -> list[tuple[float, float]]:
    """[(seconds of fn, seconds of the probe)], each fn() timed right after a probe so that
    both see the same load; fn returns the seconds to count (None: all of its call)."""
    a = np.ones(cells)
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        a *= 1.0000001
        t1 = time.perf_counter()
        counted = fn()
        t2 = time.perf_counter()
        out.append((t2 - t1 if counted is None else counted, t1 - t0))
    return out


def _medians(pairs: list[tuple[float, float]]) -> tuple[float, float, float]:
    """(median ms, median probe ms, median ratio) of _paired's pairs."""
    return (float(np.median([t for t, _ in pairs])) * 1e3, float(np.median([p for _, p in pairs])) * 1e3,
            float(np.median([t / p for t, p in pairs])))


def measure(world_spec: str, shape: tuple[int, int, int], sonars: int, repeat: int) -> dict:
    """One configuration, in this process: the figures named in the module's docstring."""
    world = load_map(world_spec)
    grid = PoseGrid(world, *shape, geometry=PIONEER_3DX if sonars == 8 else P3DX_16)
    table = expected_range_bins(world, grid, grid.geometry, progress=False)
    rng = np.random.default_rng(0)
    warmup = 8
    steps = _path(grid, warmup + 2 * repeat, seed=0)
    full = GridFilter(grid, table, selective=False)
    # first calls load (or compile) the kernels
    full.predict(steps[0][0])
    full.correct(_reading(grid, table, steps[0][1], rng))
    cycle = iter(range(10 ** 9))

    def from_uniform():
        delta, pose = steps[next(cycle) % len(steps)]
        full.reset_uniform()
        reading = _reading(grid, table, pose, rng)
        t0 = time.perf_counter()
        full.predict(delta)
        full.correct(reading)
        return time.perf_counter() - t0

    full_ms, probe_ms, full_ratio = _medians(_paired(grid.size, from_uniform, repeat))
    figures = {"cells": grid.size, "sonars": sonars, "probe_ms": probe_ms, "full_ms": full_ms,
               "full_ratio": full_ratio, "chunks": full.threads}
    del full
    tracker = GridFilter(grid, table, selective=True)
    tracker.set_pose(steps[0][1], (0.1, math.radians(5)))
    selective, full_updates = [], []
    for n, (delta, pose) in enumerate(steps):
        reading = _reading(grid, table, pose, rng)

        def update(delta=delta, reading=reading):
            tracker.predict(delta)
            tracker.correct(reading)
        done = tracker.selective_updates
        pair = _paired(grid.size, update, 1)
        if n >= warmup:
            (selective if tracker.selective_updates > done else full_updates).append(pair[0])
    tracking_ms, _, tracking_ratio = _medians(selective or full_updates)
    every = selective + full_updates
    figures.update({"tracking_ms": tracking_ms, "tracking_ratio": tracking_ratio,
                    "tracking_mean_ratio": float(sum(t for t, _ in every) / sum(p for _, p in every)),
                    "selective_share": len(selective) / len(every),
                    "tracking_error_m": float(tracker.estimate().pose.distance_to(steps[-1][1]))})
    del tracker
    if grid.size <= NUMPY_MAX_CELLS:
        ref = GridFilter(grid, table, backend="numpy")
        reading = _reading(grid, table, steps[1][1], rng)

        def reference_update():
            ref.predict(steps[1][0])
            ref.correct(reading)
        numpy_ms, _, numpy_ratio = _medians(_paired(grid.size, reference_update, max(2, repeat // 4)))
        figures.update({"numpy_ms": numpy_ms, "numpy_ratio": numpy_ratio})
    default = default_sensor(grid.geometry)
    learners = [m.learner(grid.geometry.n_sonars, grid.geometry.max_range)
                for m in (default, replace(default, alternatives=()))]
    refits = [[], []]
    for _ in range(repeat):  # alternating, so both see the same load
        for times, learner in zip(refits, learners):
            t0 = time.perf_counter()
            learner.refit()
            times.append(time.perf_counter() - t0)
    figures["refit_ms"], figures["refit_one_start_ms"] = (float(np.median(t)) * 1e3 for t in refits)
    figures["refit_ratio"] = figures["refit_ms"] / full_ms
    figures["refit_starts_ratio"] = figures["refit_ms"] / figures["refit_one_start_ms"]
    figures["peak_rss_mb"] = peak_rss_mb()
    return figures


def peak_rss_mb() -> float:
    """This process's peak resident memory (VmHWM), MB."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM in /proc/self/status")


def _worker(spec: dict) -> dict:
    if spec["what"] == "run":
        from .cli import main
        with tempfile.TemporaryDirectory() as tmp:
            code = main(["run", "--world", spec["world"], "--grid", "x".join(map(str, spec["shape"])),
                         "--steps", str(spec["steps"]), "--no-video", "--no-kidnap", "--start", "map",
                         "--out", str(Path(tmp) / "run")])
        return {"exit": code, "peak_rss_mb": peak_rss_mb()}
    return measure(spec["world"], tuple(spec["shape"]), spec["sonars"], spec["repeat"])


def _in_fresh_process(spec: dict) -> dict:
    done = subprocess.run([sys.executable, "-m", "beliefbot.tools.bench_filter", json.dumps(spec)],
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def run(args) -> dict:
    repeat = args.repeat or 9
    figures: dict = {}
    if getattr(args, "map", None) is None:
        for name, world, shape in CASES:
            for key, value in _in_fresh_process({"what": "filter", "world": world, "shape": shape, "sonars": 8,
                                                 "repeat": repeat}).items():
                figures[f"{name}_{key}"] = value
        return figures
    world = resolve_map(args.map)
    shape = tuple(args.grid) if getattr(args, "grid", None) else default_shape(load_map(world))
    figures["grid"] = "x".join(map(str, shape))
    for sonars in (8, 16):
        for key, value in _in_fresh_process({"what": "filter", "world": world, "shape": shape, "sonars": sonars,
                                             "repeat": repeat}).items():
            figures[f"s{sonars}_{key}"] = value
    # each against its own probe: the two processes may see different loads
    figures["sixteen_over_eight"] = figures["s16_full_ratio"] / figures["s8_full_ratio"]
    steps = getattr(args, "run_steps", None) or RUN_STEPS
    result = _in_fresh_process({"what": "run", "world": world, "shape": shape, "steps": steps})
    figures["run_steps"] = steps
    figures["run_peak_rss_mb"] = result["peak_rss_mb"]
    return figures


if __name__ == "__main__":
    print(json.dumps(_worker(json.loads(sys.argv[1]))))
