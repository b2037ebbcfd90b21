"""Benchmark: the generic estimator's vectorised update against an explicit loop, on a 20x20 grid world."""

from __future__ import annotations

import time

import numpy as np

from beliefbot.localization.discrete.gridworld import ACTIONS, COLORS, World, noisy_motion, noisy_sensor


def _loop_update(belief: list[float], T: list, O: list, a: int, o: int) -> list[float]:
    """The lab's two steps written as plain loops: the baseline."""
    n = len(belief)
    predicted = [sum(belief[j] * T[a][j][i] for j in range(n)) for i in range(n)]
    weighted = [predicted[i] * O[i][o] for i in range(n)]
    z = sum(weighted)
    return [w / z for w in weighted]


def run(args) -> dict:
    repeat = args.repeat or 500
    rng = np.random.default_rng(0)
    color = rng.integers(0, 5, (20, 20))
    squares = [[(int(x), int(y)) for x, y in np.argwhere(color == c)] for c in range(1, 5)]
    t0 = time.perf_counter()
    world = World(20, 20, *squares, (0, 0), noisy_sensor(0.2), noisy_motion, seed=0, verbose=False)
    build_s = time.perf_counter() - t0
    est = world.estimator
    actions = rng.integers(0, len(ACTIONS), repeat)
    observations = rng.integers(0, len(COLORS), repeat)

    t0 = time.perf_counter()
    for a, o in zip(actions, observations):
        est.update_action(est.actions[a])
        est.update_observation(est.observations[o])
    vector_s = (time.perf_counter() - t0) / repeat

    loops = max(1, repeat // 100)
    T, O = est.T.tolist(), est.O.tolist()
    belief = [1.0 / len(est.states)] * len(est.states)
    est.set_uniform()
    t0 = time.perf_counter()
    for a, o in zip(actions[:loops], observations[:loops]):
        belief = _loop_update(belief, T, O, int(a), int(o))
    loop_s = (time.perf_counter() - t0) / loops
    for a, o in zip(actions[:loops], observations[:loops]):
        est.update_action(est.actions[a])
        est.update_observation(est.observations[o])
    return {"states": len(est.states), "build_s": build_s, "update_us": vector_s * 1e6,
            "loop_update_us": loop_s * 1e6, "speedup_vs_loop": loop_s / vector_s,
            "max_abs_diff_vs_loop": float(np.max(np.abs(np.array(belief) - est.probabilities)))}
