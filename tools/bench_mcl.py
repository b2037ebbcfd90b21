"""Benchmark: weighting particles by exact ray casts, the numba kernel against plain numpy.

The particle filter's correct casts every sonar from every particle's pose and weighs the
particles by the sensor model's table; its predict samples the motion. Both implementations
weigh the same particles (uniform over the tutorial world and the shannon room) with the
same readings in the same run: weigh_ms is one cast-and-weigh of all particles (the kernel
the target is about), update_ms one predict + correct (resampling included, fixed count),
*_per_s their rates, speedup numpy over numba. Cases: 5,000 particles with the lab's 8
sonars and with 16 (the front ring and its mirror at the back, as on a full Pioneer ring).
"""

from __future__ import annotations

import math
import time

import numpy as np

from beliefbot.localization.mcl import MclConfig, ParticleFilter
from beliefbot.localization.sensor import LAB_SENSOR, quantize_ranges, reading_factors
from beliefbot.maps import PIONEER_3DX, Pose, RobotGeometry, load_map


def sixteen_sonars() -> RobotGeometry:
    """The lab's eight front sonars and their mirror images at the back: 16 rays."""
    back = tuple(Pose(-s.x, s.y, math.pi - s.theta) for s in reversed(PIONEER_3DX.sonars))
    return RobotGeometry("p3dx-16", PIONEER_3DX.sonars + back, PIONEER_3DX.radius,
                         PIONEER_3DX.min_range, PIONEER_3DX.max_range)


def _median_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def _case(world: str, geometry: RobotGeometry, n: int, repeat: int, numpy_repeat: int) -> dict:
    m = load_map(world)
    filters = {b: ParticleFilter(m, geometry, rng=np.random.default_rng(0), config=MclConfig(n, n), backend=b)
               for b in ("numba", "numpy")}
    rng = np.random.default_rng(1)
    reading = rng.uniform(0.3, 5.0, geometry.n_sonars)
    factors, _ = reading_factors(LAB_SENSOR.log_lut(geometry.n_sonars, geometry.max_range),
                                 quantize_ranges(reading, geometry.max_range))
    fast, ref = filters["numba"], filters["numpy"]
    ref.set_particles(fast.x, fast.y, fast.theta)
    fast.cast_and_weigh(factors)  # load (or compile) the kernel outside the timings
    same = float((fast.cast_and_weigh(factors)[0] == ref.cast_and_weigh(factors)[0]).mean())
    figures = {}
    for name, filt, reps in (("fast", fast, repeat), ("numpy", ref, numpy_repeat)):
        figures[f"{name}_weigh_ms"] = _median_ms(lambda: filt.cast_and_weigh(factors), reps)

        def update():
            filt.predict(Pose(0.05, 0.0, 0.1))
            filt.correct(reading)
        figures[f"{name}_update_ms"] = _median_ms(update, reps)
    figures["fast_weighs_per_s"] = 1e3 / figures["fast_weigh_ms"]
    figures["fast_updates_per_s"] = 1e3 / figures["fast_update_ms"]
    figures["weigh_speedup"] = figures["numpy_weigh_ms"] / figures["fast_weigh_ms"]
    figures["update_speedup"] = figures["numpy_update_ms"] / figures["fast_update_ms"]
    figures["same_bins"] = same
    return figures


#: (name, world, geometry, particles)
CASES = (("tutorial_8rays_5000", "tutorial", PIONEER_3DX, 5000),
         ("tutorial_16rays_5000", "tutorial", sixteen_sonars(), 5000),
         ("shannon_8rays_5000", "shannon", PIONEER_3DX, 5000))


def run(args) -> dict:
    repeat = args.repeat or 30
    figures: dict = {}
    for name, world, geometry, n in CASES:
        for key, value in _case(world, geometry, n, repeat, max(3, repeat // 5)).items():
            figures[f"{name}_{key}"] = value
    return figures
