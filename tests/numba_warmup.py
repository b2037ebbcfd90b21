"""numba's kernels compiled before the test workers start, in two processes at once.

numba compiles a kernel on its first call and caches the result beside the sources. On a
clean clone the cache is empty, and two test workers would each compile the same kernels at
the same moment (twice the CPU, on a machine with two cores). ``compile_kernels(part)`` calls
the kernels of one half (``PARTS``, split so that each takes about as long to compile) on
small inputs, as the library's own code calls them, so that the workers then load them from
the cache; a kernel it misses is still compiled where it is first called.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

#: the two halves: the ray caster's direct kernel, the parallel filter update and the particle
#: filter's; the ray caster's strips and the serial filter update
PARTS = (("direct", "filter-parallel", "mcl"), ("strips", "filter-serial"))


def compile_kernels(part: int) -> None:
    from beliefbot.localization import GridFilter, MotionModel, PoseGrid
    from beliefbot.localization.mcl import ParticleFilter
    from beliefbot.localization.ranges import build_expected_ranges
    from beliefbot.localization.sensor import BeamSensor, GaussianSensor
    from beliefbot.maps import Pose, load_map

    world = load_map("tutorial")
    rng = np.random.default_rng(0)
    grid = PoseGrid(world, 13, 9, 11)
    table = rng.uniform(0.1, 5.6, grid.shape + (grid.geometry.n_sonars,)).astype(np.float32)
    reading = rng.uniform(0.2, 5.0, grid.geometry.n_sonars)
    for name in PARTS[part]:
        if name in ("direct", "strips"):
            build_expected_ranges(world, PoseGrid(world, 2), method=name, progress=False)
        elif name.startswith("filter"):
            for sensor in (GaussianSensor(0.5), BeamSensor()):
                fast = GridFilter(grid, table, motion=MotionModel(jump_probability=0.01),
                                  sensor=sensor, threads=2 if name == "filter-parallel" else 1)
                fast.set_pose(Pose(1.5, 1.2, 0.4), (0.5, 0.8))
                fast.predict(Pose(0.1, 0.0, 0.1))
                fast.correct(reading)
                fast.estimate()
        else:
            particles = ParticleFilter(world, rng=rng)
            particles.set_pose(Pose(1.5, 1.2, 0.4), (0.5, 0.8))
            particles.predict(Pose(0.1, 0.0, 0.1))
            particles.correct(reading)
            particles.estimate()


def compile_in_two_processes() -> None:
    """Both halves at once, each in a fresh interpreter; raises CalledProcessError (with the
    child's error output on stderr) if one fails."""
    here = str(Path(__file__).parent)
    code = "import sys; sys.path.insert(0, sys.argv[1]); import numba_warmup as w; w.compile_kernels(int(sys.argv[2]))"
    children = [subprocess.Popen([sys.executable, "-c", code, here, str(part)])
                for part in range(len(PARTS))]
    codes = [child.wait() for child in children]
    for child, code_ in zip(children, codes):
        if code_ != 0:
            raise subprocess.CalledProcessError(code_, child.args)
